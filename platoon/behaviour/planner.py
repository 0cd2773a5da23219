"""Every vehicle's constrained motion: the controller or the RPA, bounded by eqs 5-10 + the guard.

`MotionPlanner.accel` is the one per-step decision of the system, shared by the embedded engine and
the CAV nodes: every vehicle computes its acceleration from its own speed and what it knows of the
vehicle ahead at time t, then `integrate` moves it. Elementwise numpy only, so one vehicle or ten
thousand give bit-identical results.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from platoon.behaviour.controller import CONTROLLERS, LongitudinalController, spacing_error_m
from platoon.behaviour.guard import safe_speed_mps
from platoon.model.actuation import realise, virtual_state
from platoon.model.carfollowing import (
    VanAerde,
    collision_accel_mps2,
    collision_speed_mps,
    kinematic_decel_mps2,
    predicted_spacing_m,
)
from platoon.model.dynamics import (
    FloatArray,
    coast_accel_mps2,
    min_accel_mps2,
    resistance_n,
    throttle_accel_mps2,
)
from platoon.model.params import FollowerSteadyState, Model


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
        self.controller: LongitudinalController = CONTROLLERS[ctrl.law](model)
        self.actuation = model.vehicle.actuation
        self.delay_steps = self.actuation.delay_steps(model.step_s)
        self.alpha = self.actuation.alpha(model.step_s)
        self.lag_time_constant_s = self.actuation.time_constant_s(model.step_s)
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
        actuator_mps2: FloatArray | None = None,
        pending_mps2: FloatArray | None = None,
    ) -> Plan:
        """Constrained command of each vehicle from its state and the vehicle ahead at time t.

        `spacing_m` is front to front (FAR_SPACING_M, with ahead speed = own speed and ahead accel
        0, where nothing is ahead); `controlled` marks platoon followers and joiners (eq 13),
        the others drive by the enhanced RPA (eq 10); `speed_cap_mps` is v_f, or the catch-up
        speed for joiners (above it a vehicle coasts down); `hold_speed_mps` is an imposed speed
        (an incident: the vehicle brakes to it as hard as it must), inf where none. With a
        drivetrain lag or delay, `actuator_mps2` (last step's realised acceleration) and
        `pending_mps2` (vehicles x D commands not yet acting, oldest first) give the virtual
        vehicle the guard reasons about (`platoon.model.actuation`).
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
        a_ctrl = self.controller.accel_mps2(spacing_m, v, ahead_speed_mps, ahead_accel_mps2)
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

        # The guard, on the lag-free virtual vehicle once the pipeline has acted (= (x, v) for
        # the ideal vehicle): its next speed w' = w + u dt must let it stop in time.
        w, room_m = v, spacing_m
        if not self.actuation.ideal and actuator_mps2 is not None and pending_mps2 is not None:
            w, advance_m = virtual_state(
                v, actuator_mps2, pending_mps2, self.lag_time_constant_s, -self.min_accel_mps2, dt
            )
            room_m = spacing_m - advance_m
        v_safe = safe_speed_mps(
            w, room_m, ahead_speed_mps, -self.min_accel_mps2, self.jam_spacing_m, dt
        )
        a = np.where(v_safe > 0.0, np.minimum(a, (v_safe - w) / dt), self.min_accel_mps2)
        a = np.maximum(a, self.min_accel_mps2)  # eq 9, second line
        error = np.where(
            controlled,
            spacing_error_m(spacing_m, v, self.jam_spacing_m, self.controller.time_gap_s),
            np.nan,
        )
        return Plan(a, error)


class FleetPlanner:
    """A `MotionPlanner` per vehicle type of a run (heterogeneous fleets): `accel` plans a mixed
    set of vehicles, each with its own type's parameters (`group`: its type's index)."""

    def __init__(self, models: Sequence[Model]) -> None:
        self.planners: list[MotionPlanner] = []
        for model in models:
            self.add(model)

    def add(self, model: Model) -> int:
        """A new vehicle type; returns its group index. Types share the road, the step and the
        braking limit (the guard assumes every vehicle brakes at the same a_min)."""
        planner = MotionPlanner(model)
        if self.planners:
            first = self.planners[0]
            if (model.road, model.step_s) != (
                first.model.road,
                first.model.step_s,
            ) or not np.isclose(planner.min_accel_mps2, first.min_accel_mps2):
                raise ValueError("vehicle types of one run must share road, step and a_min")
        self.planners.append(planner)
        return len(self.planners) - 1

    @property
    def min_accel_mps2(self) -> float:
        """a_min (eq 6), the same for every type."""
        return self.planners[0].min_accel_mps2

    @property
    def ideal(self) -> bool:
        """Every type's drivetrain is ideal: the command is the acceleration."""
        return all(p.actuation.ideal for p in self.planners)

    @property
    def max_delay_steps(self) -> int:
        """The longest pure delay of any type, in steps (the pipeline's width)."""
        return max(p.delay_steps for p in self.planners)

    def actuate(
        self,
        group: NDArray[np.int64],
        command_mps2: FloatArray,
        actuator_mps2: FloatArray,
        pending_mps2: FloatArray,
    ) -> FloatArray:
        """The acceleration each vehicle's drivetrain realises over this step from its command,
        and the pipeline moved on by one step, in place (`platoon.model.actuation`)."""
        realised = np.empty(command_mps2.size)
        for g, planner in enumerate(self.planners):
            idx = np.flatnonzero(group == g) if len(self.planners) > 1 else slice(None)
            d = planner.delay_steps
            if d == 0:
                acting = command_mps2[idx]
            else:
                queue = pending_mps2[idx, :d]
                acting = queue[:, 0].copy()
                queue[:, :-1] = queue[:, 1:]
                queue[:, -1] = command_mps2[idx]
                pending_mps2[idx, :d] = queue
            realised[idx] = realise(actuator_mps2[idx], acting, planner.alpha)
        return realised

    def time_gap_s(self, group: NDArray[np.int64]) -> FloatArray:
        """Each vehicle's desired time gap h_des (its controller's)."""
        gaps = np.array([p.controller.time_gap_s for p in self.planners])
        return np.asarray(gaps[group], dtype=np.float64)

    def accel(
        self,
        group: NDArray[np.int64],
        speed_mps: FloatArray,
        spacing_m: FloatArray,
        ahead_speed_mps: FloatArray,
        ahead_accel_mps2: FloatArray,
        controlled: NDArray[np.bool_],
        speed_cap_mps: FloatArray,
        hold_speed_mps: FloatArray | None = None,
        actuator_mps2: FloatArray | None = None,
        pending_mps2: FloatArray | None = None,
    ) -> Plan:
        """`MotionPlanner.accel` of each vehicle with its own type's planner (`pending_mps2`:
        vehicles x the longest delay; each type reads its own first D columns)."""
        if len(self.planners) == 1:
            planner = self.planners[0]
            return planner.accel(
                speed_mps,
                spacing_m,
                ahead_speed_mps,
                ahead_accel_mps2,
                controlled,
                speed_cap_mps,
                hold_speed_mps,
                actuator_mps2,
                None if pending_mps2 is None else pending_mps2[:, : planner.delay_steps],
            )
        accel, error = np.empty(speed_mps.size), np.empty(speed_mps.size)
        for g, planner in enumerate(self.planners):
            idx = np.flatnonzero(group == g)
            if idx.size:
                plan = planner.accel(
                    speed_mps[idx],
                    spacing_m[idx],
                    ahead_speed_mps[idx],
                    ahead_accel_mps2[idx],
                    controlled[idx],
                    speed_cap_mps[idx],
                    None if hold_speed_mps is None else hold_speed_mps[idx],
                    None if actuator_mps2 is None else actuator_mps2[idx],
                    None if pending_mps2 is None else pending_mps2[idx, : planner.delay_steps],
                )
                accel[idx], error[idx] = plan.accel_mps2, plan.spacing_error_m
        return Plan(accel, error)


def integrate(
    position_m: FloatArray, speed_mps: FloatArray, accel_mps2: FloatArray, step_s: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Constant acceleration over the step, stopping exactly at v = 0 (never reversing).

    Returns the new position, the new speed, and the effective acceleration (v' - v) / dt that the
    vehicle reports in its beacon and burns fuel with.
    """
    v_end = speed_mps + accel_mps2 * step_s
    stops = v_end < 0.0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        stop_distance = np.where(stops, speed_mps * speed_mps / (-2.0 * accel_mps2), 0.0)
    distance = np.where(stops, stop_distance, 0.5 * (speed_mps + v_end) * step_s)
    v_next = np.maximum(v_end, 0.0)
    return position_m + distance, v_next, (v_next - speed_mps) / step_s
