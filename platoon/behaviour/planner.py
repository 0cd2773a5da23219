"""Every vehicle's constrained motion: the controller or the RPA, bounded by eqs 5-10 + the guard.

`MotionPlanner.accel` is the one per-step decision of the system, shared by the embedded engine and
the CAV nodes: every vehicle computes its acceleration from its own speed and what it knows of the
vehicle ahead at time t, then `integrate` moves it. The equations are one kernel, `_plan_kernel`:
a loop over the vehicles, each computed alone in the order of the model's functions (eqs 1-10
in `platoon.model`, eq 13 in `behaviour.controller`, the guard in `behaviour.guard`), so one
vehicle or ten thousand give bit-identical results. The engine runs it compiled, everyone else
interpreted (`platoon.model.jit`), so a lockstep run (the CAV nodes interpreted) equalling the
embedded run byte for byte checks the two against each other.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoon.behaviour.controller import CONTROLLERS, LongitudinalController, TimeGapController
from platoon.model.actuation import realise, virtual_state
from platoon.model.carfollowing import VanAerde
from platoon.model.dynamics import FloatArray, kernel_constants, min_accel_mps2
from platoon.model.jit import compiled, kernel
from platoon.model.params import (
    GRAVITY_MPS2,
    KMH_PER_MPS,
    FollowerSteadyState,
    Model,
)


class _K(IntEnum):
    """Columns of a vehicle type's row of kernel constants (`MotionPlanner.constants`)."""

    DT, DT2, AERO, ROLL, ROLL_C1, ROLL_C2, GRADE_N, ENGINE, FRICTION, THROTTLE, MASS = range(11)
    TWO_BD, SJ = 11, 12
    VA = 13  #: the road's Van Aerde constants: v_f, c3 v_f, c1, c1 v_f, c2, 4 c3 (6 columns)
    FOLLOWER_ON = 19  #: 1: followers are capped by their own Van Aerde steady state
    FVA = 20  #: its constants, as VA
    H, LAMBDA, OWN_LAW, COLL_DEN, B, GUARD_K4, TWO_B, GUARD_K5, A_MIN = range(26, 35)
    KMH = 35  #: km/h per m/s (constants are passed: a compiled kernel freezes a global's value)
    N = 36


def _van_aerde_row(va: VanAerde) -> list[float]:
    vf = va.free_speed_mps
    return [vf, va.c3_s * vf, va.c1_m, va.c1_m * vf, va.c2_m2ps, 4.0 * va.c3_s]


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
        ctrl_law = self.controller
        #: the controller is eq 13's own, which the kernel computes itself
        self.own_law = isinstance(ctrl_law, TimeGapController) and (
            ctrl_law.jam_spacing_m == road.jam_spacing_m
        )
        #: this type's row of the kernel's constants (`_K`)
        self.constants = self._constants()
        self._fleet: FleetPlanner | None = None

    def _constants(self) -> list[float]:
        """Each constant as the numpy functions computed it (Python floats, left to right), so
        that the kernel's arithmetic is theirs."""
        m = self.model
        veh, road, dt = m.vehicle, m.road, m.step_s
        ctrl = self.controller
        b = -self.min_accel_mps2
        follower = self.follower_van_aerde or self.road_van_aerde
        row = [
            dt,
            dt**2,
            *kernel_constants(veh, road),
            2.0 * veh.desired_decel_mps2,
            road.jam_spacing_m,
            *_van_aerde_row(self.road_van_aerde),
            float(self.follower_van_aerde is not None),
            *_van_aerde_row(follower),
            ctrl.time_gap_s,
            ctrl.gain_per_s if isinstance(ctrl, TimeGapController) else 0.0,
            float(self.own_law),
            max(veh.desired_decel_mps2 + GRAVITY_MPS2 * road.grade, 1e-3),
            b,
            0.25 * (b * dt) ** 2,
            2.0 * b,
            -0.5 * b * dt,
            self.min_accel_mps2,
            KMH_PER_MPS,
        ]
        assert len(row) == _K.N
        return row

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
        vehicle the guard reasons about (`platoon.model.actuation`). The equations are
        `_plan_kernel`'s.
        """
        if self._fleet is None:
            self._fleet = FleetPlanner.of(self)
        return self._fleet.accel(
            np.zeros(np.size(speed_mps), np.int64),
            speed_mps,
            spacing_m,
            ahead_speed_mps,
            ahead_accel_mps2,
            controlled,
            speed_cap_mps,
            hold_speed_mps,
            actuator_mps2,
            pending_mps2,
        )


class FleetPlanner:
    """A `MotionPlanner` per vehicle type of a run (heterogeneous fleets): `accel` plans a mixed
    set of vehicles, each with its own type's parameters (`group`: its type's index).

    `compiled`: run the kernel compiled by numba (the embedded engine), else interpreted (a CAV
    node's one vehicle: no numba start-up); both give the same bits.
    """

    def __init__(self, models: Sequence[Model], compiled: bool = False) -> None:
        self.planners: list[MotionPlanner] = []
        self.compiled = compiled
        self._table: NDArray[np.float64] = np.zeros((0, _K.N))
        for model in models:
            self.add(model)

    @classmethod
    def of(cls, planner: MotionPlanner) -> FleetPlanner:
        """A fleet of one existing type."""
        fleet = cls([])
        fleet.planners.append(planner)
        fleet._table = np.array([planner.constants])
        return fleet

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
        self._table = np.vstack((self._table, [planner.constants]))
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
        n = np.size(speed_mps)
        v = np.asarray(speed_mps, dtype=np.float64)
        spacing = np.asarray(spacing_m, dtype=np.float64)
        ahead_v = np.asarray(ahead_speed_mps, dtype=np.float64)
        # What the guard reasons about: the vehicle itself, or its lag-free virtual vehicle.
        w, room = v, spacing
        if actuator_mps2 is not None and pending_mps2 is not None and not self.ideal:
            w, room = v.copy(), spacing.copy()
            for g, planner in enumerate(self.planners):
                if planner.actuation.ideal:
                    continue
                idx = np.flatnonzero(group == g)
                w[idx], advance = virtual_state(
                    v[idx],
                    actuator_mps2[idx],
                    pending_mps2[idx, : planner.delay_steps],
                    planner.lag_time_constant_s,
                    -planner.min_accel_mps2,
                    planner.model.step_s,
                )
                room[idx] = spacing[idx] - advance
        # A controller other than eq 13's is asked for its raw acceleration here.
        raw = np.zeros(0)
        if not all(p.own_law for p in self.planners):
            raw = np.zeros(n)
            for g, planner in enumerate(self.planners):
                idx = np.flatnonzero(group == g)
                raw[idx] = planner.controller.accel_mps2(
                    spacing[idx], v[idx], ahead_v[idx], np.asarray(ahead_accel_mps2)[idx]
                )
        hold = np.zeros(0) if hold_speed_mps is None else hold_speed_mps
        accel, error = np.empty(n), np.empty(n)
        args: list[Any] = [
            group,
            self._table,
            v,
            spacing,
            ahead_v,
            np.asarray(ahead_accel_mps2, dtype=np.float64),
            np.asarray(controlled, dtype=np.bool_),
            np.asarray(speed_cap_mps, dtype=np.float64),
            np.asarray(hold, dtype=np.float64),
            w,
            room,
            raw,
        ]
        kernel: Callable[..., None] = _plan_kernel
        if self.compiled:
            kernel = _compiled_plan_kernel()
        else:  # on Python floats (numpy scalars are slower): the same IEEE arithmetic
            args = [a.tolist() for a in args]
        kernel(*args, accel, error)
        return Plan(accel, error)


@functools.cache
def _compiled_plan_kernel() -> Callable[..., None]:
    return compiled(_plan_kernel)


def _plan_kernel(
    group: Any,
    table: Any,
    v_: Any,
    s_: Any,
    av_: Any,
    aa_: Any,
    controlled: Any,
    cap: Any,
    hold: Any,
    w_: Any,
    room_: Any,
    raw: Any,
    accel: Any,
    error: Any,
) -> None:
    """Eqs 5-10, 13 and the guard for each vehicle: `accel` and `error` (eq 11, nan for RPA
    drivers) written in place. Arrays (compiled) or lists (interpreted) of the vehicles; each
    line is the numpy function it stands for, with its operations in the same order and
    np.minimum / np.maximum's choice on ties and NaN, so the bits are the same."""

    def lo(a: float, b: float) -> float:  # np.minimum
        return a if a < b or a != a else b

    def hi(a: float, b: float) -> float:  # np.maximum
        return a if a > b or a != a else b

    def div(a: float, b: float) -> float:  # numpy's a / b: +-inf or nan for b = 0
        return a / b if b != 0.0 else a * math.copysign(math.inf, b)

    def van_aerde(k: Any, c: int, s: float) -> float:  # VanAerde.speed_mps
        vf = k[c]
        b = s + k[c + 1] - k[c + 2]
        t = s * vf - k[c + 3] - k[c + 4]
        a = b * b - k[c + 5] * t
        v = div(2.0 * t, b + math.sqrt(hi(a, 0.0)))
        v = 0.0 if v < 0.0 else v  # np.clip
        return vf if v > vf else v

    for i in range(len(v_)):
        k = table[group[i]]
        v, s, av, aa = v_[i], s_[i], av_[i], aa_[i]
        dt, sj = k[_K.DT], k[_K.SJ]
        # dynamics.resistance_n, tractive_force_n, throttle_accel_mps2, coast_accel_mps2
        v_kmh = v * k[_K.KMH]
        resist = (
            k[_K.AERO] * v * v + k[_K.ROLL] * (k[_K.ROLL_C1] * v_kmh + k[_K.ROLL_C2]) / 1000.0
        ) + k[_K.GRADE_N]
        force = lo(div(k[_K.ENGINE], v_kmh), k[_K.FRICTION])
        a_max = (k[_K.THROTTLE] * force - resist) / k[_K.MASS]
        a_coast = -resist / k[_K.MASS]
        # carfollowing.predicted_spacing_m, collision_speed_mps; eq 10 for RPA drivers
        s_next = s + (av - v) * dt + 0.5 * aa * k[_K.DT2]
        ahead_next = hi(av + aa * dt, 0.0)
        v_collision = math.sqrt(hi(ahead_next * ahead_next + k[_K.TWO_BD] * (s_next - sj), 0.0))
        v_rpa = lo(lo(v + a_max * dt, van_aerde(k, _K.VA, s_next)), v_collision)
        v_rpa = hi(v_rpa, lo(v_collision, v + a_coast * dt))
        a_rpa = (v_rpa - v) / dt
        # platoon members: eq 13 (controller.TimeGapController), eq 10's bounds
        h = k[_K.H]
        own = k[_K.OWN_LAW] != 0.0
        a_ctrl = (k[_K.LAMBDA] * (s - sj - h * v) + av - v) / h if own else raw[i]
        a_ctrl = lo(a_ctrl, (v_collision - v) / dt)
        if k[_K.FOLLOWER_ON] != 0.0:
            a_ctrl = lo(a_ctrl, (van_aerde(k, _K.FVA, s_next) - v) / dt)
        a = a_ctrl if controlled[i] else a_rpa
        a = lo(a, a_max)  # eq 9, first line
        a = lo(a, hi((cap[i] - v) / dt, a_coast))  # the speed cap: coast down above it
        if len(hold) > 0:
            a = lo(a, (hold[i] - v) / dt)
        # eq 9, second line with eqs 7-8 (carfollowing.kinematic_decel_mps2), if braking
        closing = hi(v * v - av * av, 0.0)
        room = s - sj
        stuck = math.inf if closing > 0.0 else 0.0  # at jam spacing: brake fully if closing
        b_kin = closing / (2.0 * room) if room > 0.0 else stuck
        if a <= 0.0:
            a = lo(a, -(b_kin * b_kin) / k[_K.COLL_DEN])
        # the guard (guard.safe_speed_mps) on the vehicle or its virtual one
        w = w_[i]
        guard_room = room_[i] - sj + av * av / (2.0 * k[_K.B])
        disc = k[_K.GUARD_K4] + k[_K.TWO_B] * guard_room - k[_K.B] * w * dt
        v_safe = k[_K.GUARD_K5] + math.sqrt(hi(disc, 0.0)) if disc >= 0.0 else -1.0
        a = lo(a, (v_safe - w) / dt) if v_safe > 0.0 else k[_K.A_MIN]
        accel[i] = hi(a, k[_K.A_MIN])
        error[i] = s - sj - h * v if controlled[i] else math.nan


def integrate(
    position_m: FloatArray,
    speed_mps: FloatArray,
    accel_mps2: FloatArray,
    step_s: float,
    compiled: bool = False,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Constant acceleration over the step, stopping exactly at v = 0 (never reversing).

    Returns the new position, the new speed, and the effective acceleration (v' - v) / dt that the
    vehicle reports in its beacon and burns fuel with. `compiled` as for `FleetPlanner`.
    """
    x0, v0, a0 = (np.asarray(a, dtype=np.float64) for a in (position_m, speed_mps, accel_mps2))
    x, v, a = np.empty(v0.size), np.empty(v0.size), np.empty(v0.size)
    if compiled:
        kernel(_integrate, True)(x0, v0, a0, step_s, x, v, a)
    else:  # on Python floats, as `FleetPlanner.accel`
        _integrate(x0.tolist(), v0.tolist(), a0.tolist(), step_s, x, v, a)
    return x, v, a


def _integrate(x0: Any, v0: Any, a0: Any, dt: float, x: Any, v: Any, a: Any) -> None:
    """`integrate` for each vehicle: the trapezoid, or the distance to the stop if v would
    turn negative within the step (v^2 / (-2 a))."""
    for i in range(len(v0)):
        u = v0[i]
        v_end = u + a0[i] * dt
        stops = v_end < 0.0
        distance = u * u / (-2.0 * a0[i]) if stops else 0.5 * (u + v_end) * dt
        v_next = v_end if v_end > 0.0 or v_end != v_end else 0.0  # np.maximum(v_end, 0)
        x[i], v[i], a[i] = x0[i] + distance, v_next, (v_next - u) / dt
