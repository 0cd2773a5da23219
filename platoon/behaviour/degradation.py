"""Graceful degradation: what a CAV drives on when its V2V link to the vehicle ahead fails.

Ploeg et al.'s ladder (v2x.md): fresh V2V -> cooperative control (the platoon's time gap);
V2V stale or lost -> radar-only control with a larger, string-stable time gap (and out of the
platoon: formation splits at a degraded member); radar lost too -> a safe stop with hazard
lights (a CAV node whose sensing stops, real time); the platform's watchdog brakes a vehicle
whose controller missed its deadline (the world, real time). Degrading is immediate; recovering
takes `recover_s` of fresh data in a row (hysteresis), so a flaky link does not flap.

`perceive` is the one function that turns a CAV's radar reading and the beacons it holds into
its controller's inputs and its next mode; the embedded engine calls it on every CAV at once,
a CAV node on arrays of one, with bit-identical results.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from platoon.behaviour.guard import FAR_SPACING_M
from platoon.behaviour.stability import stabilised
from platoon.comms.channel import Channel
from platoon.comms.radar import Radar
from platoon.model.params import Model
from platoon.types import LinkMode

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


_COOPERATIVE, _RADAR = int(LinkMode.COOPERATIVE), int(LinkMode.RADAR)
MAX_WINDOW_STEPS = 60  #: within the burst history's bits and the beacons' lockstep QoS depth


@dataclass(frozen=True)
class Degradation:
    """The scenario's `degradation:` section."""

    fresh_s: float = 0.5  #: V2V data older than this are stale
    recover_s: float = 1.0  #: fresh this long in a row before cooperative again
    radar_time_gap_s: float = 1.2  #: h of radar-only control (raised to its stable bound)

    def window_steps(self, step_s: float) -> int:
        """How many steps of beacons (ages 0..W-1) can still be fresh: fresh_s, and at most
        `MAX_WINDOW_STEPS` (steps below 10 ms only)."""
        return min(math.floor(self.fresh_s / step_s + 1e-9) + 1, MAX_WINDOW_STEPS)

    def recover_steps(self, step_s: float) -> int:
        """R = recover_s / dt: a CAV whose data are fresh from step s on is cooperative again
        at step s + R (fresh for recover_s, R + 1 fresh steps in a row)."""
        return max(1, math.ceil(self.recover_s / step_s - 1e-9))


def radar_model(model: Model, degradation: Degradation) -> Model:
    """A vehicle type under radar-only control: its time gap raised to `radar_time_gap_s` and
    to its drivetrain's string-stable bound (models.md s5); the engine and a CAV node both
    plan with it."""
    h = max(model.controller.time_gap_s, degradation.radar_time_gap_s)
    radar, _ = stabilised(replace(model, controller=replace(model.controller, time_gap_s=h)))
    return radar


@dataclass
class Candidates:
    """The beacons of each receiver's vehicle ahead it may use: (n, W) arrays, age 0 first.

    `present`: the sender reported its state at that step (a live CAV on the road);
    `distance_m`: |x_sender - x_receiver| then
    (inf where the receiver had no state yet).
    """

    present: BoolArray
    position_m: FloatArray
    speed_mps: FloatArray
    accel_mps2: FloatArray
    distance_m: FloatArray


@dataclass
class Perception:
    """A CAV's controller inputs for this step and its link state after it."""

    spacing_m: FloatArray
    ahead_speed_mps: FloatArray
    ahead_accel_mps2: FloatArray
    radar_control: BoolArray  #: drive the radar-only law (degraded, behind a connected vehicle)
    mode: IntArray
    fresh_since: IntArray  #: step from which the data have been fresh (recovering), else -1
    used_age: IntArray  #: age (steps) of the beacon used, -1 where the radar was used
    sent: int  #: beacons of this step transmitted to a receiver that needed them
    delivered: int  #: of those, received
    link_sender: IntArray  #: the connected vehicle ahead it listens to (0: none)
    link_since: IntArray  #: the step from which it has (-1: none)


def perceive(
    channel: Channel,
    radar: Radar,
    degradation: Degradation,
    seed: int,
    step: int,
    step_s: float,
    receiver_id: IntArray,
    sender_id: IntArray,
    connected: BoolArray,
    candidates: Candidates,
    bad_bits: IntArray,
    mode: IntArray,
    fresh_since: IntArray,
    own_position_m: FloatArray,
    radar_spacing_m: FloatArray,
    radar_speed_mps: FloatArray,
    ahead_accel_mps2: FloatArray,
    link_sender: IntArray | None = None,
    link_since: IntArray | None = None,
    max_decel_mps2: float | None = None,
    upper_spacing_m: FloatArray | None = None,
    upper_speed_mps: FloatArray | None = None,
) -> Perception:
    """The newest beacon of the vehicle ahead that has arrived (fresh if within the window),
    else the radar's worst case; the COOPERATIVE <-> RADAR transitions (other modes are kept).
    `connected`: the vehicle ahead is a live CAV now (its beacons are expected); a CAV behind
    anything else drives on its radar and keeps its mode. A link is judged only once it has had
    a whole window to deliver (`link_sender` and `link_since`: the sender listened to and since
    when; None: since ever), so a CAV that has just found a new vehicle ahead, and not yet
    heard it, is acquiring, not degraded.

    Stale V2V data are conservative for the guard: the vehicle ahead never reverses, and from
    its state at step j it cannot stop before x_j + v_j^2 / (2 b), so using (x_j, v_j) as they
    are (not extrapolated) under-estimates the room it leaves.

    The cap (a lie that passed `platoon.behaviour.misbehaviour` is harmless): the beacon's
    spacing is at most the radar's upper bound S = reading + gap bound (`upper_spacing_m`, real
    time: that bound carried to the beacon's time), and, given `max_decel_mps2` (B, the
    guard's), the room the guard reads from it, s + v^2 / (2B) (`guard.safe_speed_mps`), at
    most S + V^2 / (2B), V = speed reading + speed bound: the speed ahead is lowered to fit.
    It never binds on an honest beacon, fresh or stale: the beacon of step j <= now is the
    world's state then (lockstep), x_j <= x_now (no reversing) so s_j <= s_now <= S; and the
    state now is reachable from step j braking at most at B (every type shares a_min), so
    x_j + v_j^2 / (2B) <= x_now + v_now^2 / (2B) <= S + V^2 / (2B). A cap on the speed alone
    (v <= V) would bind on honest stale beacons of a braking vehicle, whose speed then was
    higher than now: conservative (less room assumed), but it would change honest lossy runs;
    capping the room is exactly what the guard needs and changes no honest run. Without B (the
    engine, whose beacons are the world's states) only the spacing cap applies; neither binds
    in an honest run, so the engine and the CAVs stay bit-identical. A lie within the cap can
    still claim up to the radar's noise band (2 x the bound) more than the truth: with a
    perfect radar it gains nothing.
    """
    c = candidates
    n, width = c.present.shape
    ages = np.arange(width, dtype=np.int64)
    sent_steps = step - ages
    ok = c.present & channel.arrives(
        seed,
        step_s,
        sender_id[:, None],
        receiver_id[:, None],
        sent_steps[None, :],
        c.distance_m,
        bad_bits[:, None],
        now_step=step,
    )
    ok &= connected[:, None]  # a vehicle ahead that no longer beacons is not trusted at all
    fresh = ok.any(axis=1)
    chosen = np.where(fresh, np.argmax(ok, axis=1), -1)
    # This step's beacon, counted once, when sent (its latency aside).
    sent = connected & channel.transmitted(sender_id, step, step_s)
    got = sent & channel.arrives(
        seed, step_s, sender_id, receiver_id, np.full(n, step), c.distance_m[:, 0], bad_bits
    )
    # Transitions: degrade at once; recover after recover_steps of fresh data in a row.
    window = degradation.window_steps(step_s)  # (a real-time CAV gives one candidate)
    if link_sender is None or link_since is None:
        since = np.where(connected, step - window, -1)  # judged at once
    else:
        kept = connected & (link_sender == sender_id) & (link_since >= 0)
        since = np.where(kept, link_since, np.where(connected, step, -1))
    judged = connected & (step - since >= window)
    mode, fresh_since = mode.copy(), fresh_since.copy()
    degrade = (mode == _COOPERATIVE) & judged & ~fresh
    mode[degrade] = _RADAR
    radar_mode = mode == _RADAR
    fresh_since[radar_mode & ~(connected & fresh)] = -1
    start = radar_mode & connected & fresh & (fresh_since < 0)
    fresh_since[start] = step
    recovered = (
        radar_mode & (fresh_since >= 0) & (step - fresh_since >= degradation.recover_steps(step_s))
    )
    mode[recovered] = _COOPERATIVE
    fresh_since[recovered] = -1
    # Inputs: the fresh beacon, else the radar's worst case.
    rows = np.arange(n)
    pick = np.maximum(chosen, 0)
    worst_spacing, worst_speed = radar.worst_case(radar_spacing_m, radar_speed_mps)
    top_spacing, top_speed = _radar_upper(radar, radar_spacing_m, radar_speed_mps)
    if upper_spacing_m is not None:
        top_spacing = upper_spacing_m
    if upper_speed_mps is not None:
        top_speed = upper_speed_mps
    v2v_spacing = np.minimum(c.position_m[rows, pick] - own_position_m, top_spacing)
    v2v_speed = c.speed_mps[rows, pick]
    if max_decel_mps2 is not None:
        two_b = 2.0 * max_decel_mps2
        room = top_spacing + top_speed * top_speed / two_b - v2v_spacing  # >= 0: v2v capped
        with np.errstate(invalid="ignore"):
            fits = np.sqrt(np.maximum(room * two_b, 0.0))
        v2v_speed = np.where(v2v_speed * v2v_speed / two_b > room, fits, v2v_speed)
    spacing = np.where(fresh, v2v_spacing, worst_spacing)
    speed = np.where(fresh, v2v_speed, worst_speed)
    accel = np.where(fresh, c.accel_mps2[rows, pick], ahead_accel_mps2)
    return Perception(
        spacing,
        speed,
        accel,
        (mode == _RADAR) & connected,
        mode,
        fresh_since,
        chosen,
        int(sent.sum()),
        int(got.sum()),
        np.where(connected, sender_id, 0),
        since,
    )


#: Slack on the cap so that rounding never makes it bind on the truth (1 um, 1 um/s).
_CAP_SLACK = 1e-6


def _radar_upper(
    radar: Radar, spacing_m: FloatArray, ahead_speed_mps: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The largest spacing and speed ahead a reading allows (the truth is at most this; inf
    where the radar sees nothing)."""
    seen = spacing_m < FAR_SPACING_M
    top_spacing = np.where(seen, spacing_m + (radar.gap_noise_m + _CAP_SLACK), np.inf)
    top_speed = np.where(seen, ahead_speed_mps + (radar.speed_noise_mps + _CAP_SLACK), np.inf)
    return top_spacing, top_speed
