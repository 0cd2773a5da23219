"""The world's intake of CAV beacons: which one is a vehicle's state, and which are refused.

A beacon that passed the screen and its signature still has to be a state the vehicle can be
in: the world referees it against its own state of the vehicle (eqs 5, 6, 9) and refuses it if
not, counted, instead of taking the vehicle over, so a rogue's lie cannot push an honest
vehicle out of the run. In lockstep the first plausible state for a step is the one; a second,
different one signed for the same step is equivocation (a key that lies), booked as such.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from platoon.agents.screening import Refusal
from platoon.agents.watchdog import discontinuity
from platoon.agents.world import dead_reckon, implausible
from platoon.model.params import Model
from platoon.types import Beacon, VehicleClass, WorldSnapshot


class Taken(Enum):
    """What became of a beacon."""

    STATE = "state"  #: the vehicle's state from now on
    HELLO = "hello"  #: its node is up (seq 0)
    OLD = "old"  #: older than the state held (a transient-local history delivered late)
    DUPLICATE = "duplicate"  #: the state held for its step, again
    REFUSED = "refused"  #: implausible or equivocating (see `BeaconIntake.refusal`)


@dataclass
class BeaconIntake:
    """The latest state of each CAV as its beacons give it, refereed against the world's."""

    lockstep: bool
    step_s: float
    beacons: dict[int, Beacon] = field(default_factory=dict)  #: latest per vehicle
    seen_s: dict[int, float] = field(default_factory=dict)  #: when it arrived (wall), s
    hello: set[int] = field(default_factory=set)  #: vehicles whose nodes said hello
    refusal: tuple[Refusal, str] | None = None  #: why the last REFUSED one was refused
    _state: dict[int, tuple[float, float]] = field(default_factory=dict)  #: world (x, v)
    _step: int = 0
    _stamp_s: float = 0.0

    def world_at(self, snap: WorldSnapshot) -> None:
        """The world's state of every CAV at the start of the step (what beacons continue)."""
        cav = snap.vehicle_class == VehicleClass.CAV
        ids = snap.vehicle_id[cav].tolist()
        x, v = snap.position_m[cav].tolist(), snap.speed_mps[cav].tolist()
        self._state = dict(zip(ids, zip(x, v, strict=True), strict=True))
        self._step, self._stamp_s = snap.step, snap.stamp_s

    def take(
        self, vid: int, beacon: Beacon, model: Model, now_s: float, watched: bool = False
    ) -> Taken:
        """File a screened, verified beacon of `vid` arriving at wall time `now_s`; `watched`:
        the platform's watchdog drives the vehicle (it judges the hand-back itself)."""
        if beacon.seq == 0:
            self.hello.add(vid)
            return Taken.HELLO
        known = self.beacons.get(vid)
        if known is not None and beacon.step < known.step:
            return Taken.OLD
        if self.lockstep and known is not None and known.step == beacon.step:
            if known == beacon:
                return Taken.DUPLICATE
            self.refusal = (Refusal.EQUIVOCATION, f"two different beacons for step {beacon.step}")
            return Taken.REFUSED
        why = None if watched else self._referee(vid, beacon, model)
        if why is not None:
            self.refusal = (Refusal.IMPLAUSIBLE, why)
            return Taken.REFUSED
        self.beacons[vid], self.seen_s[vid] = beacon, now_s
        return Taken.STATE

    def _referee(self, vid: int, beacon: Beacon, model: Model) -> str | None:
        """Why a beacon cannot be the vehicle's state, or None. Lockstep: the next step's state
        under the vehicle's bounds; real time: carried to the end of this tick, it must continue
        the world's state within one step (as the watchdog judges it)."""
        state = self._state.get(vid)
        if state is None:
            return None  # not on the road yet: nothing to referee against
        x, v = state
        if self.lockstep:
            if beacon.step != self._step + 1:
                return f"a state for step {beacon.step} during step {self._step}"
            return implausible(x, v, beacon.position_m, beacon.speed_mps, model)
        at_s = self._stamp_s + self.step_s
        return discontinuity(x, v, dead_reckon(beacon, at_s), model)

    def reported_step(self, vid: int) -> int:
        """The step of the vehicle's latest state, -1 if none."""
        beacon = self.beacons.get(vid)
        return -1 if beacon is None else beacon.step
