"""Misbehaviour detection for insiders: plausibility checks on the beacons of the vehicle ahead.

Signatures stop outsiders; a CAV with a valid key can still lie (v2x.md, the VeReMi classes).
Each CAV judges the beacons of its vehicle ahead against physics and its own radar, and a
sender whose beacon fails a check is distrusted for `distrust_s` after its last implausible
beacon: its beacons count as absent, so the CAV drives radar-only (`LinkMode.RADAR`) through
the degradation ladder, and it says so in its own beacons (`Beacon.distrusted_id`). A lie that
passes every check is made harmless by `perceive`'s cap (`platoon.behaviour.degradation`).

The checks (`Suspicion`), with `Bounds` the motion every honest CAV of the run keeps:

- SPEED_BOUND: 0 <= v <= the highest speed cap (the catch-up speed) + `max_speed_margin_mps`.
- ACCEL_BOUND: a_min - tol <= a <= a_hi + tol: eq 6 (corrected, models.md s1) below; above,
  eq 5 with eq 1's friction cap, R_a, R_r >= 0 (eqs 2-3) and eq 4's grade: a_max =
  (F - R_a - R_r - R_g) / m <= g (p_ta mu - G), whatever a vehicle's mass and power.
- CONTINUITY: the beacon within the reachable set (`reach`) of the sender's last accepted one.
- RADAR_POSITION, RADAR_SPEED: the radar's reading of the vehicle ahead within the beacon's
  reachable set at the sensing's time, widened by the radar's noise bound and a tolerance.
- EQUIVOCATION: two different beacons of one sender for one step (real time: one seq).

Why an honest beacon never raises one (lockstep). The world takes a CAV's beacon as its state,
so an honest beacon's (x, v) is the world's state exactly. Its motion is `integrate`'s: constant
acceleration a in [a_min, a_hi] over each step (the planner clips at eq 6 and eq 5's throttle
level; a drivetrain lag only averages such commands), stopping at v = 0, never reversing; so
every later beacon lies in the continuous-time reachable set of an earlier one (`reach` is
exact for such motion), and v never exceeds the speed caps but by a drivetrain's overshoot
(the margin). The radar's reading of step k is the world's state of step k plus noise within
`Radar`'s bound (speed clipped at 0, which only shrinks an error), and the beacon compared is
the one of step k: the difference is at most the noise bound. The tolerances only absorb
rounding. Real time adds clocks, under two assumptions with c = `clock_tolerance_s`: a
beacon's stamp (its sender's tick + dt) is within c / 2 of the time of the state it carries
(tick jitter), and the world's sensing is its newest beacon of the sender, at most c old,
dead reckoned at constant acceleration (`agents.world.dead_reckon`). The reading then differs
from the motion through the beacon compared by the noise, the two stamps' errors (together
within c of time: the reachable set over [tau - c, tau + c], tau the stamps' difference) and
the dead reckoning's departure from a motion within the bounds over at most c: at most
(a_hi - a_min) c^2 / 2 in position and (a_hi - a_min) c in speed, which the real-time radar
checks add. Between two beacons the motion took (seq difference) dt (every control tick
integrates dt) or, after the watchdog's hand-back, about the stamps' difference: the continuity
check takes the hull of both, +- c.

What it cannot catch: a lie within the radar's noise bound plus the tolerance. The radar's noise
is drawn afresh each step, so a lie d beyond the tolerance tol is caught with probability
(d - tol) / (2 b) per step; a lie within tol never is, and gains at most tol. Until it is
caught a larger lie gains at most the radar's band 2 b (`perceive`'s cap); with a perfect
radar, nothing.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, fields
from enum import StrEnum

from platoon.comms.radar import Radar
from platoon.model.dynamics import min_accel_mps2
from platoon.model.params import GRAVITY_MPS2, Model
from platoon.types import Beacon

MAX_SENDERS = 8  #: senders a detector remembers (the vehicles ahead of late); oldest dropped
MAX_DETECTIONS = 64  #: detections an agent keeps for its node to report; oldest dropped


class Suspicion(StrEnum):
    """Why a beacon is implausible (the value is what detections and events say)."""

    CONTINUITY = "continuity"  #: not reachable from the sender's previous beacon
    SPEED_BOUND = "speed_bound"  #: speed < 0 or above the class's highest cap
    ACCEL_BOUND = "accel_bound"  #: acceleration outside eqs 5-6 for the class
    RADAR_POSITION = "radar_position"  #: where the radar sees the vehicle ahead, it is not
    RADAR_SPEED = "radar_speed"  #: the radar's speed of the vehicle ahead disagrees
    EQUIVOCATION = "equivocation"  #: two different beacons of one sender for one step


@dataclass(frozen=True)
class Plausibility:
    """The scenario's `plausibility:` section: the checks' slack and the distrust period."""

    position_tolerance_m: float = 0.1  #: continuity: beyond the reachable set (rounding)
    speed_tolerance_mps: float = 0.1  #: continuity: beyond the reachable speeds (rounding)
    accel_tolerance_mps2: float = 0.05  #: beyond eqs 5-6 (rounding of (v' - v) / dt)
    #: above the highest speed cap (the catch-up speed): a drivetrain's overshoot, about
    #: a_hi (lag + delay): 0.7 m/s for hil.yaml's 0.1 s + 0.1 s
    max_speed_margin_mps: float = 2.0
    #: beacon against radar, beyond the radar's noise bound (`Radar.gap_noise_m`): rounding
    #: and real time's unmodelled slop. A lie within it is never caught (fresh noise each step
    #: catches larger ones soon): it is what a lie can gain against the 0.68 m bumper gap
    #: the guard leaves at a stop (s_j - length)
    radar_position_tolerance_m: float = 0.1
    #: as above, beyond `Radar.speed_noise_mps`
    radar_speed_tolerance_mps: float = 0.1
    #: real time: a beacon's stamp against the motion it carries, and the age of the beacon
    #: the world dead-reckons the sensing from (two 10 Hz periods)
    clock_tolerance_s: float = 0.2
    distrust_s: float = 10.0  #: a sender stays distrusted this long after its last lie
    enabled: bool = True  #: off: every beacon is trusted (the cap in `perceive` stays)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "enabled":
                if not isinstance(value, bool):
                    raise ValueError(f"enabled: must be true or false, got {value!r}")
            elif not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{f.name}: must be a finite number >= 0, got {value!r}")
        if self.distrust_s <= 0:
            raise ValueError(f"distrust_s: must be > 0, got {self.distrust_s!r}")

    def distrust_steps(self, step_s: float) -> int:
        """Steps a sender stays distrusted after an implausible beacon (at least one)."""
        return max(1, math.ceil(self.distrust_s / step_s - 1e-9))


@dataclass(frozen=True)
class Bounds:
    """The motion every honest CAV of a run keeps (the class's, whatever its mass and power)."""

    min_accel_mps2: float  #: a_min, eq 6 corrected (models.md s1), < 0
    max_accel_mps2: float  #: a_hi = g (p_ta mu - G) >= eq 5's a_max at any speed (eqs 1-4)
    max_speed_mps: float  #: the highest speed cap: the catch-up speed (paper p. 9)

    @classmethod
    def of(cls, model: Model) -> Bounds:
        """The bounds of `model`'s road and vehicle class (fleet overrides change mass, power
        and the drivetrain, none of which raises a_hi or changes a_min)."""
        veh, road = model.vehicle, model.road
        a_hi = GRAVITY_MPS2 * (veh.tractive_axle_share * road.friction_coefficient - road.grade)
        cap = model.platooning.catchup_speed_factor * road.free_speed_mps
        return cls(min_accel_mps2(veh, road), max(a_hi, 0.0), cap)


@dataclass(frozen=True)
class Reach:
    """Where and how fast a vehicle can be: closed intervals."""

    position_lo_m: float
    position_hi_m: float
    speed_lo_mps: float
    speed_hi_mps: float

    def widened(self, position_m: float, speed_mps: float) -> Reach:
        """Each interval widened by the given slack on both sides."""
        return Reach(
            self.position_lo_m - position_m,
            self.position_hi_m + position_m,
            self.speed_lo_mps - speed_mps,
            self.speed_hi_mps + speed_mps,
        )

    def has_position(self, position_m: float) -> bool:
        """`position_m` is within (NaN is not)."""
        return self.position_lo_m <= position_m <= self.position_hi_m

    def has_speed(self, speed_mps: float) -> bool:
        """`speed_mps` is within (NaN is not)."""
        return self.speed_lo_mps <= speed_mps <= self.speed_hi_mps


def _least_distance_m(speed_mps: float, span_s: float, decel_mps2: float) -> float:
    """The least distance covered in `span_s` ending (or starting) at `speed_mps` when the
    speed changes at most at `decel_mps2` (>= 0) and never goes below 0."""
    if speed_mps >= decel_mps2 * span_s:
        return speed_mps * span_s - 0.5 * decel_mps2 * span_s * span_s
    return speed_mps * speed_mps / (2.0 * decel_mps2)


def _at(position_m: float, speed_mps: float, tau_s: float, bounds: Bounds) -> Reach:
    """Exact reachable set `tau_s` later (tau < 0: earlier) of a vehicle at (x, v), with
    a in [a_min, a_hi] and v >= 0 (never reversing)."""
    brake, push = -bounds.min_accel_mps2, bounds.max_accel_mps2
    x, v = position_m, speed_mps
    if tau_s >= 0.0:
        t = tau_s
        return Reach(
            x + _least_distance_m(v, t, brake),
            x + v * t + 0.5 * push * t * t,
            max(v - brake * t, 0.0),
            v + push * t,
        )
    t = -tau_s  # before: it came from faster (braking) or slower (pushing), never reversing
    return Reach(
        x - (v * t + 0.5 * brake * t * t),
        x - _least_distance_m(v, t, push),
        max(v - push * t, 0.0),
        v + brake * t,
    )


def reach(
    position_m: float, speed_mps: float, tau_lo_s: float, tau_hi_s: float, bounds: Bounds
) -> Reach:
    """The reachable set of (x, v) over every time offset in [tau_lo, tau_hi] (signed).

    Both position bounds grow with tau (a vehicle never reverses), so the union's positions
    are [lo(tau_lo), hi(tau_hi)]; the speed bounds widen away from tau = 0 on either side, so
    its speeds are the hull of the two ends'.
    """
    a = _at(position_m, speed_mps, tau_lo_s, bounds)
    b = _at(position_m, speed_mps, tau_hi_s, bounds)
    return Reach(
        a.position_lo_m,
        b.position_hi_m,
        min(a.speed_lo_mps, b.speed_lo_mps),
        max(a.speed_hi_mps, b.speed_hi_mps),
    )


@dataclass(frozen=True)
class RadarFix:
    """The radar's vehicle ahead: where (own position + spacing) and how fast, at a step."""

    sender_id: int  #: the vehicle it is (the sensing's ahead_id)
    position_m: float
    speed_mps: float
    step: int
    time_s: float


@dataclass
class SenderRecord:
    """What a detector remembers of one sender."""

    last: Beacon | None = None  #: its newest beacon that passed every check
    newest: Beacon | None = None  #: its newest beacon judged
    distrusted_until_step: int = -1  #: distrusted at steps < this
    first_detected_step: int = -1  #: -1: never
    implausible: int = 0  #: beacons that failed a check


class Detector:
    """One receiver's plausibility checks and its distrust of senders (a few, bounded).

    Steps are the receiver's: the sensing's in lockstep, its control ticks in real time.
    """

    def __init__(self, plausibility: Plausibility, model: Model, radar: Radar) -> None:
        self.plausibility = plausibility
        self.bounds = Bounds.of(model)
        self.radar = radar
        self.step_s = model.step_s
        self.distrust_steps = plausibility.distrust_steps(model.step_s)
        self._senders: OrderedDict[int, SenderRecord] = OrderedDict()
        #: (sender, step, suspicion) of each distrust begun, oldest first (bounded)
        self.detections: list[tuple[int, int, str]] = []

    def record(self, sender_id: int) -> SenderRecord | None:
        """What it remembers of `sender_id` (None: nothing)."""
        return self._senders.get(sender_id)

    def newest_step(self, sender_id: int) -> int | None:
        """The step of the newest beacon of `sender_id` judged (None: none)."""
        rec = self._senders.get(sender_id)
        return None if rec is None or rec.newest is None else rec.newest.step

    def distrusts(self, sender_id: int, step: int) -> bool:
        """`sender_id`'s beacons are not to be used at `step`."""
        rec = self._senders.get(sender_id)
        return rec is not None and step < rec.distrusted_until_step

    def distrusted(self, step: int) -> int:
        """The sender distrusted at `step` that was detected last (0: none)."""
        for sender, step_found, _ in reversed(self.detections):
            if step_found <= step and self.distrusts(sender, step):
                return sender
        return 0

    def equivocation(self, sender_id: int, step: int) -> Suspicion | None:
        """A second, different beacon of `sender_id` for one step came in: distrust it."""
        if not self.plausibility.enabled:
            return None
        return self._flag(self._touch(sender_id), sender_id, step, Suspicion.EQUIVOCATION)

    def judge(
        self, beacon: Beacon, step: int, fix: RadarFix | None = None, *, realtime: bool = False
    ) -> Suspicion | None:
        """Check one beacon (each once: an identical one again is not judged) against the bounds,
        the sender's last accepted beacon and `fix` (the radar, if it sees this sender); an
        implausible one starts or extends the sender's distrust from `step`."""
        if not self.plausibility.enabled:
            return None
        sender = beacon.vehicle_id
        rec = self._touch(sender)
        newest = rec.newest
        if newest is not None and _key(beacon, realtime) == _key(newest, realtime):
            if beacon == newest:
                return None
            return self._flag(rec, sender, step, Suspicion.EQUIVOCATION)
        found = self._check(beacon, rec.last, fix, realtime)
        if newest is None or _key(beacon, realtime) > _key(newest, realtime):
            rec.newest = beacon
        if found is None:
            if rec.last is None or _key(beacon, realtime) > _key(rec.last, realtime):
                rec.last = beacon
            return None
        return self._flag(rec, sender, step, found)

    def _check(
        self, b: Beacon, last: Beacon | None, fix: RadarFix | None, realtime: bool
    ) -> Suspicion | None:
        p, bd, dt = self.plausibility, self.bounds, self.step_s
        if not 0.0 <= b.speed_mps <= bd.max_speed_mps + p.max_speed_margin_mps:
            return Suspicion.SPEED_BOUND
        tol_a = p.accel_tolerance_mps2
        if not bd.min_accel_mps2 - tol_a <= b.accel_mps2 <= bd.max_accel_mps2 + tol_a:
            return Suspicion.ACCEL_BOUND
        if not (math.isfinite(b.position_m) and math.isfinite(b.stamp_s)):
            return Suspicion.CONTINUITY
        c = p.clock_tolerance_s if realtime else 0.0
        if last is not None:
            if realtime:  # the motion took the seq's steps, or the stamps' time (hand-back)
                by_seq, by_stamp = (b.seq - last.seq) * dt, b.stamp_s - last.stamp_s
                lo, hi = min(by_seq, by_stamp) - c, max(by_seq, by_stamp) + c
            else:
                lo = hi = (b.step - last.step) * dt
            r = reach(last.position_m, last.speed_mps, lo, hi, bd)
            r = r.widened(p.position_tolerance_m, p.speed_tolerance_mps)
            if not (r.has_position(b.position_m) and r.has_speed(b.speed_mps)):
                return Suspicion.CONTINUITY
        if fix is not None and fix.sender_id == b.vehicle_id:
            tau = fix.time_s - b.stamp_s if realtime else (fix.step - b.step) * dt
            spread = bd.max_accel_mps2 - bd.min_accel_mps2  # dead reckoning's error, real time
            r = reach(b.position_m, b.speed_mps, tau - c, tau + c, bd).widened(
                self.radar.gap_noise_m + p.radar_position_tolerance_m + 0.5 * spread * c * c,
                self.radar.speed_noise_mps + p.radar_speed_tolerance_mps + spread * c,
            )
            if not r.has_position(fix.position_m):
                return Suspicion.RADAR_POSITION
            if not r.has_speed(fix.speed_mps):
                return Suspicion.RADAR_SPEED
        return None

    def _touch(self, sender_id: int) -> SenderRecord:
        """The sender's record, made the most recent (the oldest beyond MAX_SENDERS dropped)."""
        rec = self._senders.get(sender_id)
        if rec is None:
            rec = self._senders[sender_id] = SenderRecord()
            while len(self._senders) > MAX_SENDERS:
                self._senders.popitem(last=False)
        self._senders.move_to_end(sender_id)
        return rec

    def _flag(
        self, rec: SenderRecord, sender_id: int, step: int, suspicion: Suspicion
    ) -> Suspicion:
        if not self.distrusts(sender_id, step):  # a distrust begins: one detection
            self.detections.append((sender_id, step, suspicion.value))
            del self.detections[:-MAX_DETECTIONS]
        if rec.first_detected_step < 0:
            rec.first_detected_step = step
        rec.implausible += 1
        rec.distrusted_until_step = max(rec.distrusted_until_step, step + self.distrust_steps)
        return suspicion


def _key(beacon: Beacon, realtime: bool) -> int:
    """What orders one sender's beacons: the step (lockstep), the seq (real time: several
    control ticks may share a sensing step)."""
    return beacon.seq if realtime else beacon.step
