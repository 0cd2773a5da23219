"""The compiled kernels against independent implementations.

The planner's kernel inlines eqs 5-10, 13 and the guard for speed; here it must equal, bit for bit,
the same step composed from the per-equation functions of `platoon.model` and `platoon.behaviour`
(which the correction tests check against models.md), both interpreted and compiled. The whole
engine compiled must equal the engine with every kernel interpreted (`PLATOON_JIT=0`), on a
corridor with ramps, lane changes, merges and platoon formation.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from runtime_helpers import ROOT

from platoon.behaviour.controller import spacing_error_m
from platoon.behaviour.guard import safe_speed_mps
from platoon.behaviour.planner import FleetPlanner, MotionPlanner
from platoon.model.actuation import virtual_state
from platoon.model.carfollowing import (
    collision_accel_mps2,
    collision_speed_mps,
    kinematic_decel_mps2,
    predicted_spacing_m,
)
from platoon.model.dynamics import coast_accel_mps2, resistance_n, throttle_accel_mps2
from platoon.model.params import (
    Controller,
    FollowerSteadyState,
    Model,
    Platooning,
    Road,
    Vehicle,
)

FloatArray = np.ndarray


def reference_accel(
    p: MotionPlanner,
    v: FloatArray,
    spacing_m: FloatArray,
    ahead_v: FloatArray,
    ahead_a: FloatArray,
    controlled: FloatArray,
    cap: FloatArray,
    hold: FloatArray | None,
    actuator: FloatArray | None,
    pending: FloatArray | None,
) -> tuple[FloatArray, FloatArray]:
    """One planning step from the per-equation functions (the engine's pre-kernel numpy code)."""
    m = p.model
    veh, road, dt = m.vehicle, m.road, m.step_s
    resist_n = resistance_n(v, veh, road)
    a_max = throttle_accel_mps2(v, veh, road, resist_n)  # eq 5 at gamma (models.md s1)
    a_coast = coast_accel_mps2(v, veh, road, resist_n)
    s_next = predicted_spacing_m(spacing_m, v, ahead_v, ahead_a, dt)  # eq 10's terms
    ahead_next = np.maximum(ahead_v + ahead_a * dt, 0.0)
    v_collision = collision_speed_mps(ahead_next, s_next, veh, road)
    v_rpa = np.minimum(np.minimum(v + a_max * dt, p.road_van_aerde.speed_mps(s_next)), v_collision)
    v_rpa = np.maximum(v_rpa, np.minimum(v_collision, v + a_coast * dt))
    a_rpa = (v_rpa - v) / dt
    a_ctrl = p.controller.accel_mps2(spacing_m, v, ahead_v, ahead_a)  # eq 13
    a_ctrl = np.minimum(a_ctrl, (v_collision - v) / dt)
    if p.follower_van_aerde is not None:
        a_ctrl = np.minimum(a_ctrl, (p.follower_van_aerde.speed_mps(s_next) - v) / dt)
    a = np.where(controlled, a_ctrl, a_rpa)
    a = np.minimum(a, a_max)  # eq 9
    a = np.minimum(a, np.maximum((cap - v) / dt, a_coast))
    if hold is not None:
        a = np.minimum(a, (hold - v) / dt)
    b_kin = kinematic_decel_mps2(v, ahead_v, spacing_m, p.jam_spacing_m)  # eqs 7-8
    a = np.where(a <= 0.0, np.minimum(a, collision_accel_mps2(b_kin, veh, road)), a)
    w, room_m = v, spacing_m
    if not p.actuation.ideal and actuator is not None and pending is not None:
        w, advance_m = virtual_state(
            v, actuator, pending, p.lag_time_constant_s, -p.min_accel_mps2, dt
        )
        room_m = spacing_m - advance_m
    v_safe = safe_speed_mps(w, room_m, ahead_v, -p.min_accel_mps2, p.jam_spacing_m, dt)
    a = np.where(v_safe > 0.0, np.minimum(a, (v_safe - w) / dt), p.min_accel_mps2)
    a = np.maximum(a, p.min_accel_mps2)
    error = np.where(
        controlled, spacing_error_m(spacing_m, v, p.jam_spacing_m, p.controller.time_gap_s), np.nan
    )
    return a, error


MODELS = [
    Model(),
    Model(vehicle=Vehicle(actuator_lag_s=0.3, actuator_delay_s=0.2)),
    Model(
        controller=Controller(time_gap_s=1.2, gain_per_s=0.3),
        platooning=Platooning(follower_steady_state=FollowerSteadyState.PLATOON_QC),
        road=Road(grade=0.04),
    ),
    Model(
        vehicle=Vehicle(throttle=1.0),
        platooning=Platooning(follower_steady_state=FollowerSteadyState.ROAD_QC),
    ),  # fmt: skip
]
speed = st.floats(0.0, 40.0)
room = st.one_of(st.floats(6.0, 300.0), st.just(5.5556), st.floats(0.0, 8.0))  # jam spacing
accel = st.floats(-6.0, 3.0)
vehicle = st.tuples(speed, room, speed, accel, st.booleans(), st.floats(10.0, 40.0), accel)


@settings(max_examples=60, deadline=None)
@given(
    st.sampled_from(range(len(MODELS))),
    st.lists(vehicle, min_size=1, max_size=12),
    st.booleans(),
)
def test_the_planner_kernel_equals_the_equations_interpreted_and_compiled(
    which: int, rows: list[tuple[float, ...]], with_hold: bool
) -> None:
    model = MODELS[which]
    p = MotionPlanner(model)
    v, s, av, aa, ctrl, cap, act = (np.array(c) for c in zip(*rows, strict=True))
    controlled = ctrl.astype(bool)
    hold = np.where(controlled, np.inf, v * 0.5) if with_hold else None
    d = max(p.delay_steps, 1)
    pending = np.tile(act[:, None], (1, d))[:, : p.delay_steps]
    args = (v, s, av, aa, controlled, cap, hold, act, pending)
    want_a, want_e = reference_accel(p, *args)
    group = np.zeros(v.size, np.int64)
    for compiled in (False, True):
        plan = FleetPlanner([model], compiled=compiled).accel(group, *args)
        assert plan.accel_mps2.tobytes() == want_a.tobytes(), ("compiled", compiled)
        assert np.array_equal(plan.spacing_error_m, want_e, equal_nan=True)


def _engine_digest() -> str:
    """sha256 of a short corridor run's trips and trajectories (configuration E, 50 % CAVs)."""
    from platoon.engine import PAPER_CONFIGURATIONS, Simulation
    from platoon.scenario import load

    config = load(ROOT / "scenarios" / "corridor_quick.yaml")
    config = replace(
        config, duration_s=60.0, record_trajectories=True, policy=PAPER_CONFIGURATIONS["E"]
    )
    result = Simulation(config).run()
    digest = hashlib.sha256(result.trips.tobytes())
    digest.update(result.trajectories.tobytes())
    digest.update(repr((result.collisions, result.lane_changes, result.min_gap_m)).encode())
    return f"{digest.hexdigest()} {result.lane_changes} {result.trajectories.size}"


def test_the_compiled_engine_equals_the_interpreted_engine() -> None:
    """Every kernel (planner, neighbours, MOBIL, merging, formation, fuel, collisions) compiled
    by numba gives the same bits as the same kernels run by the interpreter."""
    compiled = _engine_digest()
    code = "import test_kernels; print(test_kernels._engine_digest())"
    env = {**os.environ, "PLATOON_JIT": "0", "PYTHONPATH": f"{ROOT / 'tests'}:{ROOT}"}
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    interpreted = out.stdout.strip().splitlines()[-1]
    assert interpreted == compiled
    assert int(compiled.split()[1]) > 0  # lane changes happened: MOBIL and merging ran
