"""V2V attacks of the VeReMi extension, by their F2MD attack-type ids: what a rogue broadcasts
in a target vehicle's name, as pure functions of the target's true state (issue 10 point 7).

    attack = Attack(AttackClass.CONST_POS_OFFSET, Parameters(road_length_m=3000.0), seed=1)
    attack.observe(truth)                       # every step: the delay line, the eventual stop
    forged = attack.forge(Scene(truth, others, sybil_ids))   # the beacons to send for that step

`truth` is the target's true state at the step the receivers are about to use
(`predicted_truth`: /world/state carried one step on, as the engine integrates). The node
(`nodes/attacker.py`) signs and publishes what this returns; a DataReplay re-sends the target's
captured messages themselves, so its timing is a `ReplayLine` of whatever the node keeps.

The lies follow F2MD's `MDAttack::launchAttack` (Kamel et al., "VeReMi extension", 2020; the
parameters of `F2MDParameters.h`) on one axis, the lane: a position is the front bumper's along
the road, a speed is along the lane and never negative. F2MD's map extent (RandomPosX, 3900 m)
becomes the road's length. Where F2MD has no figure (the replay lag, the DoS rate) the choice
is ours and says why. Why pure: every class is unit-tested without ROS, and the same seed gives
the same lies.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace
from enum import IntEnum
from typing import Final, Generic, TypeVar

import numpy as np

from platoon.types import Beacon, LinkMode, Role, WorldSnapshot

T = TypeVar("T")


class AttackClass(IntEnum):
    """The F2MD / VeReMi extension attack types (the values are F2MD's ids)."""

    CONST_POS = 1
    CONST_POS_OFFSET = 2
    RANDOM_POS = 3
    RANDOM_POS_OFFSET = 4
    CONST_SPEED = 5
    CONST_SPEED_OFFSET = 6
    RANDOM_SPEED = 7
    RANDOM_SPEED_OFFSET = 8
    EVENTUAL_STOP = 9
    DISRUPTIVE = 10
    DATA_REPLAY = 11
    DELAYED_MESSAGES = 12
    DOS = 13
    DOS_RANDOM = 14
    DOS_DISRUPTIVE = 15
    GRID_SYBIL = 16
    DOS_RANDOM_SYBIL = 18
    DOS_DISRUPTIVE_SYBIL = 19
    # 17 DataReplaySybil is not implemented: replaying a vehicle's signed messages under other
    # identities changes the signed content, which makes it GridSybil with old states.

    @property
    def title(self) -> str:
        """F2MD's name: `ConstPosOffset`, `DoSRandomSybil`, ..."""
        return _TITLES[self]

    @property
    def flood(self) -> bool:
        """A denial of service: messages at a rate on the wall clock, not one per step."""
        return self in _FLOODS

    @property
    def sybil(self) -> bool:
        """Speaks for identities other than the target too."""
        return self in _SYBILS

    @property
    def disruptive(self) -> bool:
        """Takes the true states of other vehicles (the Disruptive classes)."""
        return self in _DISRUPTIVE

    @property
    def replays(self) -> bool:
        """Re-sends the target's own captured messages (the node keeps them)."""
        return self is AttackClass.DATA_REPLAY


_TITLES: Final = {
    AttackClass.CONST_POS: "ConstPos",
    AttackClass.CONST_POS_OFFSET: "ConstPosOffset",
    AttackClass.RANDOM_POS: "RandomPos",
    AttackClass.RANDOM_POS_OFFSET: "RandomPosOffset",
    AttackClass.CONST_SPEED: "ConstSpeed",
    AttackClass.CONST_SPEED_OFFSET: "ConstSpeedOffset",
    AttackClass.RANDOM_SPEED: "RandomSpeed",
    AttackClass.RANDOM_SPEED_OFFSET: "RandomSpeedOffset",
    AttackClass.EVENTUAL_STOP: "EventualStop",
    AttackClass.DISRUPTIVE: "Disruptive",
    AttackClass.DATA_REPLAY: "DataReplay",
    AttackClass.DELAYED_MESSAGES: "DelayedMessages",
    AttackClass.DOS: "DoS",
    AttackClass.DOS_RANDOM: "DoSRandom",
    AttackClass.DOS_DISRUPTIVE: "DoSDisruptive",
    AttackClass.GRID_SYBIL: "GridSybil",
    AttackClass.DOS_RANDOM_SYBIL: "DoSRandomSybil",
    AttackClass.DOS_DISRUPTIVE_SYBIL: "DoSDisruptiveSybil",
}
_FLOODS: Final = frozenset(
    {
        AttackClass.DOS,
        AttackClass.DOS_RANDOM,
        AttackClass.DOS_DISRUPTIVE,
        AttackClass.DOS_RANDOM_SYBIL,
        AttackClass.DOS_DISRUPTIVE_SYBIL,
    }
)
_DISRUPTIVE: Final = frozenset(
    {AttackClass.DISRUPTIVE, AttackClass.DOS_DISRUPTIVE, AttackClass.DOS_DISRUPTIVE_SYBIL}
)
_SYBILS: Final = frozenset(
    {AttackClass.GRID_SYBIL, AttackClass.DOS_RANDOM_SYBIL, AttackClass.DOS_DISRUPTIVE_SYBIL}
)


def _key(text: str) -> str:
    return text.lower().replace("-", "").replace("_", "")


_BY_NAME: Final = {_key(c.title): c for c in AttackClass} | {_key(c.name): c for c in AttackClass}


def parse_class(text: str) -> AttackClass:
    """An attack class by its F2MD id (`2`) or name (`ConstPosOffset`, `const_pos_offset`,
    any case); a `ValueError` naming the choices otherwise."""
    stripped = text.strip()
    if stripped.isdigit() and len(stripped) <= 3:
        number = int(stripped)
        if number in AttackClass._value2member_map_:
            return AttackClass(number)
    found = _BY_NAME.get(_key(stripped))
    if found is not None:
        return found
    ids = ", ".join(f"{c.value} {c.title}" for c in AttackClass)
    raise ValueError(f"must be an attack class id or name ({ids}), got {text[:40]!r}")


@dataclass(frozen=True)
class Parameters:
    """What the lies are made of: F2MD's defaults (`F2MDParameters.h`), on the lane's axis."""

    #: F2MD RandomPosX (3900 m, its map's extent): ConstPos draws one position from
    #: [0, this] once, RandomPos one per beacon. Give the road's length (the node does).
    road_length_m: float = 3900.0
    #: F2MD RandomPosOffsetX (70 m): ConstPosOffset adds one draw from [0.8, 1.2] x this, ahead
    #: (F2MD's offset is positive); RandomPosOffset one per beacon from [-1/2, 1/2] x this.
    pos_offset_m: float = 70.0
    #: F2MD RandomSpeedX (40 m/s): ConstSpeed draws one speed from [0, this], RandomSpeed one
    #: per beacon.
    max_speed_mps: float = 40.0
    #: F2MD RandomSpeedOffsetX (7 m/s): ConstSpeedOffset adds one draw from [0.8, 1.2] x this;
    #: RandomSpeedOffset one per beacon, of either sign.
    speed_offset_mps: float = 7.0
    #: F2MD StopProb (0.01): EventualStop starts with this probability at each beacon, then
    #: reports the position it had then, standing (speed and acceleration 0), for good.
    stop_probability: float = 0.01
    #: F2MD StaleMessages_Buffer (5): DelayedMessages sends the state of this many beacons
    #: ago as the current one.
    delay_beacons: int = 5
    #: DataReplay re-sends the target's messages this late (ours; F2MD replays a neighbour's
    #: stream at once). 1 s is within the 2 s freshness window (RS_BSP_168), so only a replay
    #: cache stops an exact copy.
    replay_lag_s: float = 1.0
    #: F2MD SybilVehNumber (5): identities a Sybil attacker speaks for besides the target.
    sybils: int = 5
    #: F2MD SybilDistanceX (5 m): the ghosts' gap, bumper to bumper, in the grid behind the
    #: target; each ghost is moved by a draw from [-1/10, 1/10] x this, as F2MD does.
    sybil_gap_m: float = 5.0
    #: A DoS class's messages per second of wall time (ours: F2MD sends 4 x the beacon rate,
    #: 40 Hz; 5000 Hz is what it takes to load a Python receiver that verifies signatures).
    dos_rate_hz: float = 5000.0

    def __post_init__(self) -> None:
        for name in ("road_length_m", "pos_offset_m", "max_speed_mps", "speed_offset_mps",
                     "replay_lag_s", "sybil_gap_m", "dos_rate_hz"):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not 0.0 <= self.stop_probability <= 1.0:
            raise ValueError(f"stop_probability must be in 0..1, got {self.stop_probability!r}")
        for name in ("delay_beacons", "sybils"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class Scene:
    """What the attacker knows of one step: the target's true state for it, the true states of
    the other vehicles on the road (Disruptive takes one), the identities a Sybil may use."""

    truth: Beacon
    others: Sequence[Beacon] = ()
    sybil_ids: Sequence[int] = ()


class Attack:
    """One attacker's lies, step by step: constants drawn once, the eventual stop, the delay
    line, the Sybils' turn, all from one seeded generator (the same seed, the same lies).

    `forge` returns, for a per-step class, every beacon to send for the scene's step (none
    yet for an EventualStop that has not started, a DelayedMessages whose line is not full, a
    Disruptive alone on the road); for a DoS class, the next one message of the flood. The
    beacons keep the truth's step, stamp and sequence number: a receiver cannot tell them from
    the vehicle's own by anything but their content.
    """

    def __init__(self, kind: AttackClass, params: Parameters | None = None, seed: int = 1):
        self.kind = AttackClass(kind)
        self.params = params or Parameters()
        self.rng = np.random.default_rng([seed, int(kind)])
        p, draw = self.params, self.rng.uniform
        self.const_position_m = float(draw(0.0, p.road_length_m))  #: ConstPos
        self.const_offset_m = float(draw(0.8, 1.2) * p.pos_offset_m)  #: ConstPosOffset
        self.const_speed_mps = float(draw(0.0, p.max_speed_mps))  #: ConstSpeed
        self.const_speed_offset_mps = float(draw(0.8, 1.2) * p.speed_offset_mps)
        self.stopped_at: Beacon | None = None  #: EventualStop: the state it froze
        self._line: deque[Beacon] = deque(maxlen=p.delay_beacons + 1)
        self._turn = 0  #: the identity a Sybil flood speaks for next

    def observe(self, truth: Beacon) -> None:
        """Every step, attacking or not: the target's true state joins the delay line."""
        if not self._line or truth.step > self._line[-1].step:
            self._line.append(truth)

    def forge(self, scene: Scene) -> list[Beacon]:
        """The forged beacon(s) for the scene's step (see the class)."""
        k, truth, p, draw = AttackClass, scene.truth, self.params, self.rng.uniform
        if self.kind is k.CONST_POS:
            return [_at(truth, self.const_position_m)]
        if self.kind is k.CONST_POS_OFFSET:
            return [_at(truth, truth.position_m + self.const_offset_m)]
        if self.kind is k.RANDOM_POS:
            return [_at(truth, float(draw(0.0, p.road_length_m)))]
        if self.kind is k.RANDOM_POS_OFFSET:
            return [_at(truth, truth.position_m + float(draw(-0.5, 0.5)) * p.pos_offset_m)]
        if self.kind is k.CONST_SPEED:
            return [_moving(truth, self.const_speed_mps)]
        if self.kind is k.CONST_SPEED_OFFSET:
            return [_moving(truth, truth.speed_mps + self.const_speed_offset_mps)]
        if self.kind is k.RANDOM_SPEED:
            return [_moving(truth, float(draw(0.0, p.max_speed_mps)))]
        if self.kind is k.RANDOM_SPEED_OFFSET:
            sign = 1.0 if self.rng.integers(0, 2) else -1.0
            offset = sign * float(draw(0.8, 1.2)) * p.speed_offset_mps
            return [_moving(truth, truth.speed_mps + offset)]
        if self.kind is k.EVENTUAL_STOP:
            return self._eventual_stop(truth)
        if self.kind in (k.DISRUPTIVE, k.DOS_DISRUPTIVE):
            return self._as_another(truth, scene.others)
        if self.kind is k.DELAYED_MESSAGES:
            return self._delayed(truth)
        if self.kind is k.DOS:
            return [truth]
        if self.kind is k.DOS_RANDOM:
            return [self._random_state(truth)]
        if self.kind is k.GRID_SYBIL:
            return grid(truth, scene.sybil_ids[: p.sybils], p.sybil_gap_m, self.rng)
        identities = [truth.vehicle_id, *scene.sybil_ids[: p.sybils]]
        who = identities[self._turn % len(identities)]
        self._turn += 1
        if self.kind is k.DOS_RANDOM_SYBIL:
            return [replace(self._random_state(truth), vehicle_id=who)]
        if self.kind is k.DOS_DISRUPTIVE_SYBIL:
            return [replace(b, vehicle_id=who) for b in self._as_another(truth, scene.others)]
        return []  # DataReplay: the node re-sends captured messages (`ReplayLine`)

    def _eventual_stop(self, truth: Beacon) -> list[Beacon]:
        if self.stopped_at is None:
            if self.rng.uniform() >= self.params.stop_probability:
                return []
            self.stopped_at = truth
        frozen = self.stopped_at
        return [
            replace(truth, position_m=frozen.position_m, lane=frozen.lane, speed_mps=0.0,
                    accel_mps2=0.0)
        ]  # fmt: skip

    def _as_another(self, truth: Beacon, others: Sequence[Beacon]) -> list[Beacon]:
        """The kinematics of a random other vehicle, in the target's name (F2MD Disruptive)."""
        if not others:
            return []
        other = others[int(self.rng.integers(0, len(others)))]
        return [
            replace(truth, position_m=other.position_m, speed_mps=other.speed_mps,
                    accel_mps2=other.accel_mps2, lane=other.lane)
        ]  # fmt: skip

    def _delayed(self, truth: Beacon) -> list[Beacon]:
        """The state of `delay_beacons` steps ago, as the current one (F2MD StaleMessages)."""
        old = [b for b in self._line if b.step == truth.step - self.params.delay_beacons]
        if not old:
            return []
        o = old[0]
        return [
            replace(truth, position_m=o.position_m, speed_mps=o.speed_mps,
                    accel_mps2=o.accel_mps2, lane=o.lane)
        ]  # fmt: skip

    def _random_state(self, truth: Beacon) -> Beacon:
        """F2MD DoSRandom: a random position and speed."""
        p, draw = self.params, self.rng.uniform
        return replace(
            truth,
            position_m=float(draw(0.0, p.road_length_m)),
            speed_mps=float(draw(0.0, p.max_speed_mps)),
        )


def _at(truth: Beacon, position_m: float) -> Beacon:
    return replace(truth, position_m=position_m)


def _moving(truth: Beacon, speed_mps: float) -> Beacon:
    return replace(truth, speed_mps=max(speed_mps, 0.0))


def grid(
    truth: Beacon, ids: Sequence[int], gap_m: float, rng: np.random.Generator
) -> list[Beacon]:
    """F2MD GridSybil on one lane: ghosts `ids` in a column behind the target, one vehicle
    length plus `gap_m` apart (each moved by up to gap_m / 10), at the target's speed."""
    step = truth.length_m + gap_m
    out = []
    for i, vid in enumerate(ids, start=1):
        jitter = float(rng.uniform(-gap_m / 10.0, gap_m / 10.0))
        out.append(replace(truth, vehicle_id=vid, position_m=truth.position_m - i * step + jitter,
                           platoon_index=truth.platoon_index + i))  # fmt: skip
    return out


class ReplayLine(Generic[T]):
    """What a DataReplay re-sends: the item captured `lag_steps` before the step asked for
    (the node keeps the target's messages themselves, signature and all)."""

    def __init__(self, lag_steps: int, keep: int = 256) -> None:
        if lag_steps < 1:
            raise ValueError(f"lag_steps must be >= 1, got {lag_steps}")
        self.lag_steps = lag_steps
        self._items: dict[int, T] = {}
        self._keep = max(keep, lag_steps + 1)

    def add(self, step: int, item: T) -> None:
        """A captured item of `step` (the first one of a step is kept)."""
        self._items.setdefault(step, item)
        for old in sorted(self._items)[: max(len(self._items) - self._keep, 0)]:
            del self._items[old]

    def due(self, step: int) -> T | None:
        """The item to re-send at `step`, if one was captured then."""
        return self._items.get(step - self.lag_steps)


# ---- the target's truth, from the world's ground truth ----------------------------------------
def advance(
    position_m: float, speed_mps: float, accel_mps2: float, step_s: float
) -> tuple[float, float]:
    """A state one step on at constant acceleration, stopping at v = 0, as the engine
    integrates (`behaviour.planner.integrate`)."""
    v_end = speed_mps + accel_mps2 * step_s
    if v_end < 0.0 and accel_mps2 < 0.0:
        return position_m + speed_mps * speed_mps / (-2.0 * accel_mps2), 0.0
    return position_m + 0.5 * (speed_mps + v_end) * step_s, max(v_end, 0.0)


def predicted_truth(
    snapshot: WorldSnapshot, vehicle_id: int, step_s: float, last: Beacon | None = None
) -> Beacon | None:
    """The state of `vehicle_id` one step after `snapshot` (the step its beacon, sent during
    the snapshot's step, describes), or None if it is not on the road. The world does not
    publish a vehicle's sequence number, platoon index, link mode or distrust: they come from
    its `last` genuine beacon (the sequence number carried on by the steps since)."""
    where = np.flatnonzero(snapshot.vehicle_id == vehicle_id)
    if where.size == 0:
        return None
    i = int(where[0])
    step = snapshot.step + 1
    x, v = advance(
        float(snapshot.position_m[i]), float(snapshot.speed_mps[i]),
        float(snapshot.accel_mps2[i]), step_s,
    )  # fmt: skip
    seq = step if last is None else max(last.seq + step - last.step, 1)
    return Beacon(
        vehicle_id=vehicle_id,
        lane=int(snapshot.lane[i]),
        position_m=x,
        speed_mps=v,
        accel_mps2=float(snapshot.accel_mps2[i]),
        length_m=float(snapshot.length_m[i]),
        platoon_id=int(snapshot.platoon_id[i]),
        platoon_index=0 if last is None else last.platoon_index,
        role=Role(int(snapshot.role[i])),
        seq=seq,
        stamp_s=round(step * step_s, 9),
        step=step,
        link_mode=LinkMode.COOPERATIVE if last is None else last.link_mode,
        distrusted_id=0 if last is None else last.distrusted_id,
    )


def others_of(snapshot: WorldSnapshot, vehicle_id: int, step_s: float) -> list[Beacon]:
    """Every other vehicle's true state one step after `snapshot`, as beacons under their own
    ids (what a Disruptive attacker hears of its neighbours)."""
    out = []
    for vid in snapshot.vehicle_id.tolist():
        if int(vid) != vehicle_id:
            found = predicted_truth(snapshot, int(vid), step_s)
            if found is not None:
                out.append(found)
    return out


def sybil_identities(
    snapshot: WorldSnapshot, vehicle_id: int, count: int, spare_from: int
) -> list[int]:
    """The identities a Sybil speaks for: the vehicles behind the target in its lane, nearest
    first (those whose beacons the CAVs behind and the world listen to), then unused ids from
    `spare_from` on."""
    where = np.flatnonzero(snapshot.vehicle_id == vehicle_id)
    ids: list[int] = []
    if where.size:
        i = int(where[0])
        behind = (snapshot.lane == snapshot.lane[i]) & (
            snapshot.position_m < snapshot.position_m[i]
        )
        order = np.argsort(-snapshot.position_m[behind], kind="stable")
        ids = [int(v) for v in snapshot.vehicle_id[behind][order].tolist()][:count]
    spare = spare_from
    while len(ids) < count:
        if spare != vehicle_id and spare not in ids:
            ids.append(spare)
        spare += 1
    return ids
