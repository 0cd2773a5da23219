"""The project's no-collision guard (models.md s1 "also <= ..."), and the tests built on it.

Every vehicle's next speed is capped so that, braking at its limit B from the next step on, it
stops at least s_j behind where the vehicle ahead stops braking at B from now. A lane change or
a yield is admitted only where full braking still satisfies the cap for everyone involved.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Spacing standing in for "nothing ahead": far enough that no bound binds, finite so no inf - inf.
FAR_SPACING_M = 1.0e9

#: Slack on the guard's full-braking test so that rounding can never leave it just short.
_GUARD_SLACK_MPS = 1e-6


def safe_speed_mps(
    speed_mps: ArrayLike,
    spacing_m: ArrayLike,
    ahead_speed_mps: ArrayLike,
    max_decel_mps2: float,
    jam_spacing_m: float,
    step_s: float,
) -> FloatArray:
    """The highest next speed v' the guard admits, exact for the step scheme.

    From v', braking at B from the next step on, the vehicle stops at least s_j behind where the
    vehicle ahead would stop braking at B from now:
    (v + v') dt / 2 + v'^2 / (2B) <= s - s_j + v_{n-1}^2 / (2B). Full braking always satisfies it
    if it held a step earlier, so it never asks for more than a_min. Negative means "brake fully".
    """
    v = np.asarray(speed_mps, dtype=np.float64)
    vl = np.asarray(ahead_speed_mps, dtype=np.float64)
    b = max_decel_mps2
    room = np.asarray(spacing_m, dtype=np.float64) - jam_spacing_m + vl * vl / (2.0 * b)
    disc = 0.25 * (b * step_s) ** 2 + 2.0 * b * room - b * v * step_s
    return np.where(disc >= 0.0, -0.5 * b * step_s + np.sqrt(np.maximum(disc, 0.0)), -1.0)


def platform_accel_mps2(
    command_mps2: ArrayLike,
    speed_mps: ArrayLike,
    spacing_m: ArrayLike,
    ahead_speed_mps: ArrayLike,
    max_decel_mps2: float,
    jam_spacing_m: float,
    step_s: float,
) -> FloatArray:
    """What the vehicle platform lets a command do over one step, on the true state: at most
    the guard's `safe_speed_mps` (full braking where it is negative), at least -B.

    The world applies it to every real-time CAV's command, whatever its controller (late,
    starved or lied to) asked: from a state where full braking keeps the guard, the result
    keeps it too (it is the planner's last two bounds), so no command can make a collision.
    """
    a = np.asarray(command_mps2, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    v_safe = safe_speed_mps(v, spacing_m, ahead_speed_mps, max_decel_mps2, jam_spacing_m, step_s)
    a = np.where(v_safe > 0.0, np.minimum(a, (v_safe - v) / step_s), -max_decel_mps2)
    return np.maximum(a, -max_decel_mps2)


def can_brake_fully(
    speed_mps: ArrayLike,
    spacing_m: ArrayLike,
    ahead_speed_mps: ArrayLike,
    max_decel_mps2: float,
    jam_spacing_m: float,
    step_s: float,
) -> BoolArray:
    """The guard's invariant: full braking (v - B dt, not below 0) is within `safe_speed_mps`.

    Where it holds, the planner can keep the guard from then on, so a lane change that keeps it
    for both the changer and its new follower never creates a state from which a collision could
    not be avoided.
    """
    v = np.asarray(speed_mps, dtype=np.float64)
    v_safe = safe_speed_mps(v, spacing_m, ahead_speed_mps, max_decel_mps2, jam_spacing_m, step_s)
    full_brake = np.maximum(v - max_decel_mps2 * step_s, 0.0)
    return np.asarray(v_safe >= full_brake + _GUARD_SLACK_MPS, dtype=bool)


def gap_is_safe(
    leader_position_m: ArrayLike,
    leader_speed_mps: ArrayLike,
    leader_length_m: ArrayLike,
    follower_position_m: ArrayLike,
    follower_speed_mps: ArrayLike,
    max_decel_mps2: float,
    jam_spacing_m: float,
    step_s: float,
    min_gap_m: float,
    follower_virtual_speed_mps: ArrayLike | None = None,
    follower_advance_m: ArrayLike = 0.0,
) -> BoolArray:
    """One pair (leader ahead, follower behind, front-bumper positions) after a change: bumper gap
    >= min_gap and the guard's invariant. Use `leader_position_m` = +inf for "no leader". With a
    drivetrain lag or delay the follower's braking is that of its virtual vehicle (its speed,
    and how far it goes while the commands in its pipeline act: `platoon.model.actuation`)."""
    xl = np.asarray(leader_position_m, dtype=np.float64)
    xf = np.asarray(follower_position_m, dtype=np.float64)
    none = np.isinf(xl)
    spacing = np.where(none, FAR_SPACING_M, xl - xf)
    gap_ok = spacing - np.asarray(leader_length_m, dtype=np.float64) >= min_gap_m
    w = follower_speed_mps if follower_virtual_speed_mps is None else follower_virtual_speed_mps
    if follower_virtual_speed_mps is not None:
        spacing = spacing - np.where(none, 0.0, follower_advance_m)
    brake_ok = can_brake_fully(
        w,
        spacing,
        np.where(none, w, leader_speed_mps),
        max_decel_mps2,
        jam_spacing_m,
        step_s,
    )
    return np.asarray(none | (gap_ok & brake_ok), dtype=bool)
