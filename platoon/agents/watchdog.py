"""The vehicle platform's watchdog, as the world models it for each CAV in real time.

A controller that misses its deadline (no beacon for `deadline_s`) or reports a state that does
not continue the vehicle's motion gets the platform's fallback at once: the engine brakes it to
a stop under the no-collision guard (`LinkMode.FALLBACK`, hazard lights), from the world's own
state of it; nothing is extrapolated blind, and a vehicle never jumps. The controller takes the
vehicle back only through a hand-back: it adopts the state the world's sensing gives it
(`Sensing.fallback`), and once its beacons continue that state the world records a HANDBACK and
follows them again. A controller silent for `takeover_s` is replaced by the driver (TAKEOVER).
Between those, the world follows a controller's commands (its beacons' accelerations) through
the guard on the true state (`Simulation.finish_step`'s `plant`), so a stale, late or forged
command can slow a vehicle but never move it into a collision.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import Enum

from platoon.agents.world import dead_reckon
from platoon.engine.booking import ReportedState
from platoon.model.dynamics import max_accel_mps2, min_accel_mps2
from platoon.model.params import Model
from platoon.types import Beacon

#: Slack of the continuity check on a real-time clock (beacons and ticks are not aligned).
POSITION_SLACK_M = 1.0
SPEED_SLACK_MPS = 2.0


class Verdict(Enum):
    """What the world does with one CAV this tick."""

    REPORT = "report"  #: follow its beacon (dead-reckoned to the tick)
    FALLBACK = "fallback"  #: the watchdog fires now: the platform brakes it
    HOLD = "hold"  #: still in fallback: the platform keeps braking it
    HANDBACK = "handback"  #: its controller continues the fallback state: follow it again
    TAKEOVER = "takeover"  #: silent too long: the driver takes over


@dataclass(frozen=True)
class Decision:
    """A verdict, the state to apply (REPORT, HANDBACK) and why (FALLBACK, TAKEOVER)."""

    verdict: Verdict
    state: ReportedState | None = None
    detail: str = ""


def discontinuity(x_m: float, v_mps: float, state: ReportedState, model: Model) -> str | None:
    """Why a reported end-of-tick state cannot continue (x, v) within one step (eqs 5, 6 and
    the slack of an unaligned clock), or None."""
    dt = model.step_s
    a_max = float(max_accel_mps2(v_mps, model.vehicle, model.road))
    a_min = min_accel_mps2(model.vehicle, model.road)
    moved = state.position_m - x_m
    if not -POSITION_SLACK_M <= moved <= v_mps * dt + 0.5 * a_max * dt * dt + POSITION_SLACK_M:
        return f"a jump of {moved:+.2f} m in one step from {v_mps:.2f} m/s"
    lo, hi = v_mps + a_min * dt - SPEED_SLACK_MPS, v_mps + a_max * dt + SPEED_SLACK_MPS
    if not lo <= state.speed_mps <= hi:
        return f"speed {state.speed_mps:.2f} m/s from {v_mps:.2f} m/s in one step"
    return None


@dataclass
class Watchdog:
    """Deadline, fallback and hand-back of every CAV (wall-clock times, s)."""

    deadline_s: float  #: a beacon at least this often, or the fallback
    takeover_s: float  #: in fallback this long: the driver takes over
    fallback_since_s: dict[int, float] = field(default_factory=dict)

    def decide(
        self,
        vehicle_id: int,
        now_s: float,
        seen_s: float | None,
        beacon: Beacon | None,
        x_m: float,
        v_mps: float,
        at_s: float,
        model: Model,
    ) -> Decision:
        """This tick's verdict for one CAV: `seen_s` is when its latest beacon arrived, (x, v)
        the world's state of it, `at_s` the sim time the tick ends."""
        since = self.fallback_since_s.get(vehicle_id)
        state = None if beacon is None else dead_reckon(beacon, at_s)
        why = None if state is None else discontinuity(x_m, v_mps, state, model)
        if since is not None:
            if now_s - since > self.takeover_s:
                del self.fallback_since_s[vehicle_id]
                return Decision(Verdict.TAKEOVER, detail=f"in fallback for {now_s - since:.1f} s")
            fresh = seen_s is not None and seen_s > since and now_s - seen_s <= self.deadline_s
            if fresh and state is not None and why is None:
                del self.fallback_since_s[vehicle_id]
                return Decision(Verdict.HANDBACK, _forward(state, x_m))
            return Decision(Verdict.HOLD)
        if seen_s is None or state is None or now_s - seen_s > self.deadline_s:
            silent = "no beacon yet" if seen_s is None else f"no beacon for {now_s - seen_s:.2f} s"
            return self._fire(vehicle_id, now_s, f"{silent} (deadline {self.deadline_s:g} s)")
        if why is not None:
            return self._fire(vehicle_id, now_s, f"its state does not continue: {why}")
        return Decision(Verdict.REPORT, _forward(state, x_m))

    def _fire(self, vehicle_id: int, now_s: float, detail: str) -> Decision:
        self.fallback_since_s[vehicle_id] = now_s
        return Decision(Verdict.FALLBACK, detail=detail)


def _forward(state: ReportedState, x_m: float) -> ReportedState:
    """Never backwards: within the slack, a report behind the world's state is held there."""
    return replace(state, position_m=max(state.position_m, x_m))
