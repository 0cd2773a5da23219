"""The engine's V2V layer: the states the CAVs beaconed, the channel between them, each CAV's
perception and link mode (`platoon.behaviour.degradation`), and the books of both.

The history keeps the last W steps of every CAV's reported state (W: the freshness window), as
the CAV nodes' beacons carry them; a CAV node keeps the same window of the beacons it needs, so
`perceive` sees the same candidates in either.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoon.behaviour.degradation import Candidates, Perception, perceive, radar_model
from platoon.behaviour.planner import FleetPlanner
from platoon.comms.channel import V2vCounts
from platoon.engine.config import SimConfig
from platoon.model.jit import compiled
from platoon.model.params import Model
from platoon.road.traffic import Columns, Neighbours
from platoon.types import LinkMode, VehicleClass

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_CAV = int(VehicleClass.CAV)  # (enum lookups cost per step)


@dataclass(frozen=True)
class LinkChange:
    """A CAV's link mode changed (a degradation, a recovery, a safe stop, a watchdog)."""

    step: int
    vehicle_id: int
    before: LinkMode
    after: LinkMode
    detail: str = ""  #: why, where the engine was told (the watchdog's reason)


@dataclass(frozen=True)
class _Beaconed:
    """Every CAV's reported state at one step, by id (sorted)."""

    step: int
    vehicle_id: IntArray
    position_m: FloatArray
    speed_mps: FloatArray
    accel_mps2: FloatArray


class V2vMixin:
    """Mixed into `Simulation`, which owns these attributes."""

    config: SimConfig
    model: Model
    planner: FleetPlanner
    horizon_planner: FleetPlanner
    step_index: int
    _v: Columns

    def _init_v2v(self) -> None:
        v2x, dt = self.config.v2x, self.model.step_s
        self.v2v = V2vCounts()
        #: every link-mode change, in order (the world's events, the summary's degradations)
        self.link_changes: list[LinkChange] = []
        self._window = v2x.degradation.window_steps(dt)
        self._beaconed: deque[_Beaconed] = deque(maxlen=self._window)
        self._radar_groups: dict[int, int] = {}
        self._perfect_v2v = v2x.channel.perfect(dt) and v2x.radar.perfect
        #: the engine models the CAVs' perception and link modes (off in a real-time world,
        #: where each CAV's own radio and clock decide and its beacon reports the mode)
        self.models_links = True
        self._mode_steps = np.zeros(len(LinkMode), np.int64)  #: CAV-steps by link mode

    def _record_beacons(
        self, position_m: FloatArray, speed_mps: FloatArray, accel: FloatArray
    ) -> None:
        """The CAVs' states at the end of the step, as their beacons carry them."""
        s = self._v
        n = s["vehicle_id"].size
        ids, states = np.empty(n, np.int64), np.empty((3, n))
        m = compiled(_by_id)(
            s["vehicle_class"], s["vehicle_id"], position_m, speed_mps, accel, _CAV, ids, states
        )
        states = states[:, :m]
        self._beaconed.append(
            _Beaconed(self.step_index + 1, ids[:m], states[0], states[1], states[2])
        )

    def _candidates(self, receiver_id: IntArray, sender_id: IntArray) -> Candidates:
        """The window of beacons of each receiver's vehicle ahead (age 0 first)."""
        n, w = receiver_id.size, self._window
        present = np.zeros((n, w), bool)
        x, v, a = np.zeros((n, w)), np.zeros((n, w)), np.zeros((n, w))
        distance = np.full((n, w), np.inf)
        for beaconed in self._beaconed:
            age = self.step_index - beaconed.step
            if not 0 <= age < w or beaconed.vehicle_id.size == 0:
                continue
            ids = beaconed.vehicle_id
            js = np.minimum(np.searchsorted(ids, sender_id), ids.size - 1)
            jr = np.minimum(np.searchsorted(ids, receiver_id), ids.size - 1)
            has_s = (ids[js] == sender_id) & (sender_id > 0)
            has_r = ids[jr] == receiver_id
            present[:, age] = has_s
            x[:, age] = np.where(has_s, beaconed.position_m[js], 0.0)
            v[:, age] = np.where(has_s, beaconed.speed_mps[js], 0.0)
            a[:, age] = np.where(has_s, beaconed.accel_mps2[js], 0.0)
            gap = np.abs(beaconed.position_m[js] - beaconed.position_m[jr])
            distance[:, age] = np.where(has_s & has_r, gap, np.inf)
        return Candidates(present, x, v, a, distance)

    def connected_ahead(self, nb: Neighbours) -> NDArray[np.bool_]:
        """Each vehicle's vehicle ahead beaconed its state for this step (a live CAV)."""
        ids = self._v["vehicle_id"]
        sender = self._sender_ids(nb)
        latest = self._beaconed[-1] if self._beaconed else None
        if latest is None or latest.step != self.step_index:
            return np.zeros(ids.size, bool)
        beaconed = latest.vehicle_id  # sorted: a search, not np.isin's sort
        if beaconed.size == 0:
            return np.zeros(ids.size, bool)
        found = beaconed[np.minimum(np.searchsorted(beaconed, sender), beaconed.size - 1)]
        connected: NDArray[np.bool_] = (found == sender) & (sender > 0)
        return connected

    def _sender_ids(self, nb: Neighbours) -> IntArray:
        """The id of each vehicle's vehicle ahead (0: none, a lane's end, or a yield target)."""
        ids = self._v["vehicle_id"]
        has = (nb.leader >= 0) & (nb.yields_to < 0)
        return np.where(has, ids[np.maximum(nb.leader, 0)], 0)

    def perceive_cavs(self, nb: Neighbours) -> tuple[IntArray, Perception] | None:
        """Every CAV's perception this step (rows of the table), its link state updated and the
        radio booked; None if there is no CAV."""
        s, cfg = self._v, self.config
        if not self.models_links:
            return None
        if self._perfect_v2v:  # every beacon arrives at once: the inputs are the truth
            latest = self._beaconed[-1] if self._beaconed else None
            live = latest is not None and latest.step == self.step_index
            sent = compiled(_perfect_books)(
                s["vehicle_class"],
                nb.leader,
                nb.yields_to,
                s["vehicle_id"],
                latest.vehicle_id if live and latest is not None else np.zeros(0, np.int64),
                s["link_mode"],
                _CAV,
                self._mode_steps,
            )
            if sent:  # `V2vCounts.add` of `sent` beacons of age 0, without its np.unique
                self.v2v.sent += sent
                self.v2v.delivered += sent
                self.v2v.age_steps[0] = self.v2v.age_steps.get(0, 0) + sent
            return None
        rows = np.flatnonzero(s["vehicle_class"] == _CAV)
        if rows.size == 0:
            return None
        v2x, dt, step = cfg.v2x, self.model.step_s, self.step_index
        receiver = s["vehicle_id"][rows]
        sender = self._sender_ids(nb)[rows]
        bad = v2x.channel.advance_burst(cfg.seed, receiver, step, s["burst_bits"][rows])
        s["burst_bits"][rows] = bad
        spacing, speed = v2x.radar.reading(
            cfg.seed, receiver, step, nb.spacing_m[rows], nb.ahead_speed_mps[rows]
        )
        before = s["link_mode"][rows]
        cand = self._candidates(receiver, sender)
        p = perceive(
            v2x.channel,
            v2x.radar,
            v2x.degradation,
            cfg.seed,
            step,
            dt,
            receiver,
            sender,
            cand.present[:, 0],
            cand,
            bad,
            before,
            s["fresh_since"][rows],
            s["position_m"][rows],
            spacing,
            speed,
            nb.ahead_accel_mps2[rows],
            s["link_sender"][rows],
            s["link_since"][rows],
        )
        s["link_mode"][rows], s["fresh_since"][rows] = p.mode, p.fresh_since
        s["link_sender"][rows], s["link_since"][rows] = p.link_sender, p.link_since
        self._mode_steps += np.bincount(p.mode, minlength=len(LinkMode))
        self.v2v.add(p.sent, p.delivered, p.used_age[p.used_age >= 0])
        self._book_link_changes(receiver, before, p.mode)
        return rows, p

    def _book_link_changes(
        self, ids: IntArray, before: IntArray, after: IntArray, detail: str = ""
    ) -> None:
        for k in np.flatnonzero(before != after).tolist():
            old, new = LinkMode(int(before[k])), LinkMode(int(after[k]))
            self.link_changes.append(LinkChange(self.step_index, int(ids[k]), old, new, detail))

    def set_link_mode(self, vehicle_id: int, mode: LinkMode, detail: str) -> None:
        """Impose a CAV's link mode (the world's watchdog: FALLBACK), booked with why."""
        s = self._v
        hit = np.flatnonzero(s["vehicle_id"] == vehicle_id)
        if hit.size and s["link_mode"][hit[0]] != mode:
            before = s["link_mode"][hit].copy()
            s["link_mode"][hit] = int(mode)
            self._book_link_changes(s["vehicle_id"][hit], before, s["link_mode"][hit], detail)

    def radar_group(self, group: int) -> int:
        """The planner group of a vehicle type under radar-only control: its time gap raised to
        `radar_time_gap_s` and to its drivetrain's string-stable bound (models.md s5)."""
        found = self._radar_groups.get(group)
        if found is None:
            radar = radar_model(self.planner.planners[group].model, self.config.v2x.degradation)
            found = self.planner.add(radar)
            horizon_s = self.horizon_planner.planners[0].model.step_s
            self.horizon_planner.add(replace(radar, step_s=horizon_s))
            self._radar_groups[group] = found
        return found

    def degradations(self) -> dict[str, int]:
        """summary.json's `degradations`: link-mode changes by the mode entered."""
        counts: dict[str, int] = {}
        for change in self.link_changes:
            key = change.after.name.lower()
            counts[key] = counts.get(key, 0) + 1
        return counts

    def v2x_summary(self) -> dict[str, object]:
        """summary.json's `v2v` (the radio's books) and `degradations`."""
        books: dict[str, object] = {
            "v2v": self.v2v.summary(self.model.step_s),
            "degradations": self.degradations(),
        }
        if self._mode_steps.any():  # modelled here (embedded, lockstep): CAV-seconds by mode
            dt = self.model.step_s
            books["cav_time_in_mode_s"] = {
                mode.name.lower(): round(float(self._mode_steps[mode]) * dt, 6)
                for mode in LinkMode
            }
        return books


def _perfect_books(
    cls: Any,
    leader: Any,
    yields_to: Any,
    ids: Any,
    beaconed: Any,
    link_mode: Any,
    cav: int,
    mode_steps: Any,
) -> int:
    """The perfect channel's books of one step: each CAV's link mode counted in `mode_steps`;
    returns the beacons sent, one per CAV whose vehicle ahead (`connected_ahead`) beaconed
    this step (`beaconed`: those CAVs' ids, sorted; empty if none did)."""
    top = 0
    for q in range(len(ids)):
        top = max(top, ids[q])
    live = np.zeros(top + 1, np.bool_)  # by id: beaconed this step
    for j in range(len(beaconed)):
        if 0 < beaconed[j] <= top:
            live[beaconed[j]] = True
    sent = 0
    for q in range(len(cls)):
        if cls[q] != cav:
            continue
        mode_steps[link_mode[q]] += 1
        if leader[q] >= 0 and yields_to[q] < 0 and live[ids[leader[q]]]:
            sent += 1
    return sent


def _by_id(cls: Any, vid: Any, x: Any, v: Any, a: Any, cav: int, ids: Any, states: Any) -> int:
    """The CAVs' ids and (position, speed, accel), in id order (ids are unique: the order of a
    stable argsort), by a pass over the id range; returns how many."""
    top = 0
    for q in range(len(vid)):
        top = max(top, vid[q])
    row = np.full(top + 1, -1, np.int64)
    for q in range(len(vid)):
        if cls[q] == cav:
            row[vid[q]] = q
    m = 0
    for i in range(top + 1):
        q = row[i]
        if q >= 0:
            ids[m], states[0, m], states[1, m], states[2, m] = i, x[q], v[q], a[q]
            m += 1
    return m
