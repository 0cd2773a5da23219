"""The coordinator's logic: formation rules on each world snapshot, turned into commands.

It keeps the formation state per vehicle id (vehicles come and go), applies `update_formation`
exactly as the embedded engines do (lane by lane on a corridor's platooning lanes, cut at link
ends in per-link mode, as `CorridorSimulation.form_platoons`), and emits a command to every CAV
whose role, platoon or place changed, plus the status of every platoon whose membership changed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from platoon.behaviour.formation import FormationState, platoon_index, update_formation
from platoon.behaviour.guard import FAR_SPACING_M
from platoon.engine.config import Fleet, Overrides, SimConfig
from platoon.engine.simulation import Simulation
from platoon.model.params import Model
from platoon.types import (
    Command,
    CommandKind,
    LinkMode,
    PlatoonStatus,
    Role,
    VehicleClass,
    WorldSnapshot,
)

_KIND_OF_ROLE = {
    Role.LEADER: CommandKind.LEAD,
    Role.JOINING: CommandKind.JOIN,
    Role.FOLLOWER: CommandKind.FOLLOW,
    Role.NONE: CommandKind.LEAVE,
}


@dataclass
class _Member:
    role: int = int(Role.NONE)
    platoon_id: int = 0
    join_since_s: float = 0.0
    retry_at_s: float = 0.0
    index: int = 0
    lane: int = 0
    link_head: bool = False  #: heads a platoon cut at a link end (`formation`)


@dataclass
class Coordinator:
    """Platoon formation on the platooning lanes of a road, lane by lane (one lane: lane 0)."""

    model: Model
    #: the lanes platoons form on, in the order the engine forms them
    lanes: tuple[int, ...] = (0,)
    #: per-link platoons: the link of each position; the vehicle ahead on another link does not
    #: count, so a platoon never spans a link end (None: platoons connect across links)
    link_of: Callable[[NDArray[np.float64]], NDArray[np.int64]] | None = None
    members: dict[int, _Member] = field(default_factory=dict)
    next_platoon_id: int = 1
    command_seq: dict[int, int] = field(default_factory=dict)
    #: per-class and per-vehicle parameters (the scenario's, plus what CAV nodes announce)
    fleet: Fleet = field(default_factory=Fleet)
    _last_status: dict[int, tuple[int, ...]] = field(default_factory=dict)

    @classmethod
    def for_config(cls, config: SimConfig) -> Coordinator:
        """The coordinator of a scenario: its platooning policy on its road."""
        engine = Simulation(config)  # its model (the policy's max_size) and lanes
        per_link = engine.corridor.link_of if config.policy.per_link else None
        return cls(engine.model, engine.platoon_lanes, per_link, fleet=config.fleet)

    def set_overrides(self, vehicle_id: int, overrides: Overrides) -> None:
        """One vehicle's own parameters (its CAV node announced them), from now on."""
        if overrides == Overrides():
            return
        self.fleet = self.fleet.with_vehicle(vehicle_id, overrides)

    def _time_gaps(self, ids: list[int], classes: list[int]) -> NDArray[np.float64] | None:
        """Each vehicle's h_des where the fleet is heterogeneous, else None (the model's)."""
        if not self.fleet.by_class and not self.fleet.by_vehicle:
            return None
        return np.array(
            [
                self.fleet.model_of(self.model, v, c)[0].controller.time_gap_s
                for v, c in zip(ids, classes, strict=True)
            ]
        )

    @property
    def catchup_speed_mps(self) -> float:
        """The speed a joiner may drive at."""
        return self.model.platooning.catchup_speed_factor * self.model.road.free_speed_mps

    def decide(self, world: WorldSnapshot) -> tuple[list[Command], list[PlatoonStatus]]:
        """Apply the rules to the state of one step; commands and changed platoon statuses.

        Time is `step * step_s`, as in the engine (not the stamp, which went through integer
        nanoseconds): the join time-out must flip at exactly the same step. A vehicle whose lane
        changed since the last step has left its platoon (the engine's lane change resets its
        role and platoon, not its join timers).
        """
        m = self.model
        now_s = world.step * m.step_s
        ids = world.vehicle_id.tolist()
        lanes = world.lane.tolist()
        is_cav = world.vehicle_class == VehicleClass.CAV
        members: dict[int, _Member] = {}
        for vid, cav, ln in zip(ids, is_cav.tolist(), lanes, strict=True):
            mem = self.members.get(vid)
            # a new vehicle, a non-connected one (or a CAV the world has taken over)
            members[vid] = mem if mem is not None and cav else _Member(lane=ln)
        self.members = members
        mems = [members[v] for v in ids]
        before = [(mem.role, mem.platoon_id, mem.index, mem.link_head) for mem in mems]
        for mem, ln in zip(mems, lanes, strict=True):
            if mem.lane != ln:
                mem.role, mem.platoon_id, mem.index, mem.lane = int(Role.NONE), 0, 0, ln
                mem.link_head = False
        role = np.array([mem.role for mem in mems], np.int64)
        pid = np.array([mem.platoon_id for mem in mems], np.int64)
        join_since = np.array([mem.join_since_s for mem in mems])
        retry_at = np.array([mem.retry_at_s for mem in mems])
        index = np.array([mem.index for mem in mems], np.int64)
        head = np.array([mem.link_head for mem in mems], bool)
        target = np.zeros(len(ids), np.int64)
        x, v, lane = world.position_m, world.speed_mps, world.lane
        gaps = self._time_gaps(ids, world.vehicle_class.tolist())
        # a degraded CAV splits off and joins no one (its link mode, from its beacon)
        linked = (
            world.link_mode == LinkMode.COOPERATIVE
            if world.link_mode.size == len(ids)
            else np.ones(len(ids), bool)
        )
        order: list[NDArray[np.int64]] = []  # each platooning lane, front first
        for ln in self.lanes:
            idx = np.flatnonzero(lane == ln)
            if not idx.size:
                continue
            idx = idx[np.argsort(x[idx], kind="stable")[::-1]]  # as the engine orders a lane
            order.append(idx)
            k = idx.size
            ahead = np.arange(k, dtype=np.int64) - 1
            cut = None
            if self.link_of is not None:
                li = self.link_of(x[idx])
                cut = np.concatenate(([False], li[1:] != li[:-1]))
                ahead = np.where(cut, -1, ahead)
            xs, vs = x[idx], v[idx]
            spacing = np.where(
                ahead >= 0, np.concatenate(([FAR_SPACING_M], xs[:-1] - xs[1:])), FAR_SPACING_M
            )
            ahead_v = np.where(ahead >= 0, np.concatenate((vs[:1], vs[:-1])), vs)
            state = FormationState(
                role[idx],
                pid[idx],
                join_since[idx],
                retry_at[idx],
                self.next_platoon_id,
                link_head=head[idx],
            )
            update_formation(
                state,
                now_s,
                is_cav[idx],
                ahead,
                spacing,
                vs,
                ahead_v,
                m,
                None if gaps is None else gaps[idx],
                linked[idx],
                cut=cut,
            )
            self.next_platoon_id = state.next_platoon_id
            head[idx] = state.link_head
            role[idx], pid[idx] = state.role, state.platoon_id
            join_since[idx], retry_at[idx] = state.join_since_s, state.retry_at_s
            index[idx] = platoon_index(state.platoon_id)
            # a joiner's target, and the vehicle a head follows across its link end
            front = np.concatenate(([0], world.vehicle_id[idx[:-1]]))
            joins = (ahead >= 0) & (state.role == Role.JOINING)
            target[idx] = np.where(joins | head[idx], front, 0)
        commands: list[Command] = []
        for i, (vid, mem) in enumerate(zip(ids, mems, strict=True)):
            mem.role, mem.platoon_id = int(role[i]), int(pid[i])
            mem.join_since_s, mem.retry_at_s = float(join_since[i]), float(retry_at[i])
            mem.index, mem.link_head = int(index[i]), bool(head[i])
            if is_cav[i] and (mem.role, mem.platoon_id, mem.index, mem.link_head) != before[i]:
                commands.append(self._command(vid, mem, int(target[i]), now_s))
        front_first = np.concatenate(order) if order else np.zeros(0, np.int64)
        return commands, self._statuses(world, front_first.tolist(), now_s)

    def _command(self, vid: int, mem: _Member, target: int, now_s: float) -> Command:
        seq = self.command_seq.get(vid, 0) + 1
        self.command_seq[vid] = seq
        return Command(
            vehicle_id=vid,
            kind=_KIND_OF_ROLE[Role(mem.role)],
            platoon_id=mem.platoon_id,
            target_vehicle_id=target,
            target_lane=0,
            catchup_speed_mps=self.catchup_speed_mps,
            catchup_timeout_s=self.model.platooning.catchup_max_s,
            seq=seq,
            stamp_s=now_s,
            platoon_index=mem.index,
        )

    def _statuses(
        self, world: WorldSnapshot, front_first: list[int], now_s: float
    ) -> list[PlatoonStatus]:
        platoons: dict[int, list[int]] = {}
        speed_of: dict[int, float] = {}
        lane_of: dict[int, int] = {}
        for i in front_first:
            vid = int(world.vehicle_id[i])
            pid = self.members[vid].platoon_id
            if pid > 0:
                platoons.setdefault(pid, []).append(vid)
                speed_of.setdefault(pid, float(world.speed_mps[i]))
                lane_of.setdefault(pid, int(world.lane[i]))
        out = []
        for pid, members in platoons.items():
            if self._last_status.get(pid) != tuple(members):
                out.append(
                    PlatoonStatus(
                        platoon_id=pid,
                        leader_id=members[0],
                        member_ids=tuple(members),
                        lane=lane_of[pid],
                        speed_mps=speed_of.get(pid, 0.0),
                        max_size=self.model.platooning.max_size,
                        stamp_s=now_s,
                    )
                )
        for pid in set(self._last_status) - set(platoons):  # dissolved: an empty status
            out.append(PlatoonStatus(pid, 0, (), 0, 0.0, self.model.platooning.max_size, now_s))
        self._last_status = {pid: tuple(mem) for pid, mem in platoons.items()}
        return out
