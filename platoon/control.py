"""The platooning controller (eqs 11-14, sign corrected) and every vehicle's constrained motion.

`MotionPlanner.accel` is the one per-step decision of the system, shared by the embedded engine and
the CAV nodes: every vehicle computes its acceleration from its own speed and what it knows of the
vehicle ahead at time t, then `integrate` moves it. Elementwise numpy only, so one vehicle or ten
thousand give bit-identical results.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from platoon.carfollowing import (
    VanAerde,
    collision_accel_mps2,
    collision_speed_mps,
    kinematic_decel_mps2,
    predicted_spacing_m,
)
from platoon.dynamics import (
    FloatArray,
    coast_accel_mps2,
    min_accel_mps2,
    resistance_n,
    throttle_accel_mps2,
)
from platoon.params import Controller, FollowerSteadyState, Model

#: Spacing standing in for "nothing ahead": far enough that no bound binds, finite so no inf - inf.
FAR_SPACING_M = 1.0e9


def spacing_error_m(
    spacing_m: ArrayLike, speed_mps: ArrayLike, jam_spacing_m: float, time_gap_s: float
) -> FloatArray:
    """Eq 11: e_n = (x_{n-1} - x_n - s_j) - h_des v_n."""
    return (
        np.asarray(spacing_m, dtype=np.float64)
        - jam_spacing_m
        - time_gap_s * np.asarray(speed_mps, dtype=np.float64)
    )


def time_gap_accel_mps2(
    spacing_m: ArrayLike,
    speed_mps: ArrayLike,
    ahead_speed_mps: ArrayLike,
    controller: Controller,
    jam_spacing_m: float,
) -> FloatArray:
    """Eq 13 corrected: a_n = (lambda e_n + v_{n-1} - v_n) / h_des (models.md s1).

    From e' = (v_{n-1} - v_n) - h a_n = -lambda e; the paper's -lambda e makes e grow as
    e^{+lambda t}.
    """
    v = np.asarray(speed_mps, dtype=np.float64)
    e = spacing_error_m(spacing_m, v, jam_spacing_m, controller.time_gap_s)
    return (controller.gain_per_s * e + np.asarray(ahead_speed_mps, dtype=np.float64) - v) / (
        controller.time_gap_s
    )


def safe_speed_mps(
    speed_mps: ArrayLike,
    spacing_m: ArrayLike,
    ahead_speed_mps: ArrayLike,
    max_decel_mps2: float,
    jam_spacing_m: float,
    step_s: float,
) -> FloatArray:
    """The project's no-collision guard (models.md s1 "also <= ..."), exact for the step scheme.

    The highest next speed v' from which the vehicle, braking at its limit B from the next step on,
    stops at least s_j behind where the vehicle ahead would stop braking at B from now:
    (v + v') dt / 2 + v'^2 / (2B) <= s - s_j + v_{n-1}^2 / (2B). Full braking always satisfies it
    if it held a step earlier, so it never asks for more than a_min. Negative means "brake fully".
    """
    v = np.asarray(speed_mps, dtype=np.float64)
    vl = np.asarray(ahead_speed_mps, dtype=np.float64)
    b = max_decel_mps2
    room = np.asarray(spacing_m, dtype=np.float64) - jam_spacing_m + vl * vl / (2.0 * b)
    disc = 0.25 * (b * step_s) ** 2 + 2.0 * b * room - b * v * step_s
    return np.where(disc >= 0.0, -0.5 * b * step_s + np.sqrt(np.maximum(disc, 0.0)), -1.0)


@dataclass(frozen=True)
class Plan:
    """One step's decision for each vehicle."""

    accel_mps2: FloatArray  #: to apply over the step (the constrained command)
    spacing_error_m: FloatArray  #: eq 11, for controller vehicles (nan for the others)


class MotionPlanner:
    """Eqs 5-14 for a set of vehicles: RPA drivers and controller-driven platoon members."""

    def __init__(self, model: Model) -> None:
        self.model = model
        road, ctrl = model.road, model.controller
        self.jam_spacing_m = road.jam_spacing_m
        self.min_accel_mps2 = min_accel_mps2(model.vehicle, road)
        self.road_van_aerde = VanAerde.from_road(road)
        mode = model.platooning.follower_steady_state
        if mode is FollowerSteadyState.PLATOON_QC:
            headway_s = ctrl.time_gap_s + road.jam_spacing_m / road.free_speed_mps
            self.follower_van_aerde: VanAerde | None = VanAerde.from_road(road, 1.0 / headway_s)
        elif mode is FollowerSteadyState.ROAD_QC:
            self.follower_van_aerde = self.road_van_aerde
        else:
            self.follower_van_aerde = None

    def accel(
        self,
        speed_mps: FloatArray,
        spacing_m: FloatArray,
        ahead_speed_mps: FloatArray,
        ahead_accel_mps2: FloatArray,
        controlled: NDArray[np.bool_],
        speed_cap_mps: FloatArray,
        hold_speed_mps: FloatArray | None = None,
    ) -> Plan:
        """Constrained acceleration of each vehicle from its state and the vehicle ahead at time t.

        `spacing_m` is front to front (FAR_SPACING_M, with ahead speed = own speed and ahead accel
        0, where nothing is ahead); `controlled` marks platoon followers and joiners (eq 13),
        the others drive by the enhanced RPA (eq 10); `speed_cap_mps` is v_f, or the catch-up
        speed for joiners (above it a vehicle coasts down); `hold_speed_mps` is an imposed speed
        (an incident: the vehicle brakes to it as hard as it must), inf where none.
        """
        m = self.model
        veh, road, dt = m.vehicle, m.road, m.step_s
        v = speed_mps
        resist_n = resistance_n(v, veh, road)  # once, for both bounds
        # Eq 5's a_max at the throttle level gamma: the enhanced RPA's a(gamma) (models.md s1).
        a_max = throttle_accel_mps2(v, veh, road, resist_n)
        a_coast = coast_accel_mps2(v, veh, road, resist_n)

        # Eq 10 terms from the predicted spacing and the predicted speed of the vehicle ahead.
        s_next = predicted_spacing_m(spacing_m, v, ahead_speed_mps, ahead_accel_mps2, dt)
        ahead_next = np.maximum(ahead_speed_mps + ahead_accel_mps2 * dt, 0.0)
        v_collision = collision_speed_mps(ahead_next, s_next, veh, road)

        # RPA drivers: eq 10, with the enhanced RPA's coasting floor (models.md s1, INTEGRATION).
        v_rpa = np.minimum(
            np.minimum(v + a_max * dt, self.road_van_aerde.speed_mps(s_next)), v_collision
        )
        v_rpa = np.maximum(v_rpa, np.minimum(v_collision, v + a_coast * dt))
        a_rpa = (v_rpa - v) / dt

        # Platoon members: the time-gap controller, then eq 10's acceleration and collision terms.
        a_ctrl = time_gap_accel_mps2(
            spacing_m, v, ahead_speed_mps, m.controller, self.jam_spacing_m
        )
        a_ctrl = np.minimum(a_ctrl, (v_collision - v) / dt)
        if self.follower_van_aerde is not None:
            a_ctrl = np.minimum(a_ctrl, (self.follower_van_aerde.speed_mps(s_next) - v) / dt)

        a = np.where(controlled, a_ctrl, a_rpa)
        a = np.minimum(a, a_max)  # eq 9, first line
        # Speed cap (v_f, or the catch-up speed): above it, as after a join, slow down by coasting.
        a = np.minimum(a, np.maximum((speed_cap_mps - v) / dt, a_coast))
        if hold_speed_mps is not None:
            a = np.minimum(a, (hold_speed_mps - v) / dt)
        # Eq 9, second line: a vehicle that brakes brakes at least as hard as eq 7 asks. Not
        # applied to one that accelerates (as eq 9 reads): applied always, no one could ever close
        # up on a slower vehicle ahead, since any closing speed gives b_kin > 0.
        b_kin = kinematic_decel_mps2(v, ahead_speed_mps, spacing_m, self.jam_spacing_m)
        a = np.where(a <= 0.0, np.minimum(a, collision_accel_mps2(b_kin, veh, road)), a)  # eq 7

        v_safe = safe_speed_mps(
            v, spacing_m, ahead_speed_mps, -self.min_accel_mps2, self.jam_spacing_m, dt
        )
        a = np.where(v_safe > 0.0, np.minimum(a, (v_safe - v) / dt), self.min_accel_mps2)
        a = np.maximum(a, self.min_accel_mps2)  # eq 9, second line
        error = np.where(
            controlled,
            spacing_error_m(spacing_m, v, self.jam_spacing_m, m.controller.time_gap_s),
            np.nan,
        )
        return Plan(a, error)


def integrate(
    position_m: FloatArray, speed_mps: FloatArray, accel_mps2: FloatArray, step_s: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Constant acceleration over the step, stopping exactly at v = 0 (never reversing).

    Returns the new position, the new speed, and the effective acceleration (v' - v) / dt that the
    vehicle reports in its beacon and burns fuel with.
    """
    v_end = speed_mps + accel_mps2 * step_s
    stops = v_end < 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        stop_distance = np.where(stops, speed_mps * speed_mps / (-2.0 * accel_mps2), 0.0)
    distance = np.where(stops, stop_distance, 0.5 * (speed_mps + v_end) * step_s)
    v_next = np.maximum(v_end, 0.0)
    return position_m + distance, v_next, (v_next - speed_mps) / step_s
