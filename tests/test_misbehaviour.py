"""Misbehaviour detection for insiders (`platoon.behaviour.misbehaviour`) and the cap that makes
an undetected lie harmless (`perceive`), against figures by hand: the class's bounds (eqs 5-6),
reachable sets by the kinematics, each check on its lie, the distrust period; properties: no
honest beacon stream (lockstep, and real time under its clock assumptions) ever raises a
suspicion, every lie class of VeReMi is caught within a bounded number of steps, and no lie
gives the controller more room than the radar allows, while no honest beacon is ever capped.
The CAV agent and the lockstep protocol with liars: `test_misbehaviour_cav.py`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from platoon.agents.world import dead_reckon
from platoon.behaviour.degradation import Candidates, Degradation, perceive
from platoon.behaviour.misbehaviour import (
    MAX_SENDERS,
    Bounds,
    Detector,
    Plausibility,
    RadarFix,
    Suspicion,
    reach,
)
from platoon.behaviour.planner import integrate
from platoon.comms.channel import Channel
from platoon.comms.radar import Radar
from platoon.model.dynamics import max_accel_mps2, min_accel_mps2
from platoon.model.params import GRAVITY_MPS2, Model, Road, Vehicle
from platoon.types import Beacon, Role

MODEL = Model()
DT = MODEL.step_s
BOUNDS = Bounds.of(MODEL)
A_MIN, A_HI, V_MAX = BOUNDS.min_accel_mps2, BOUNDS.max_accel_mps2, BOUNDS.max_speed_mps
RADAR = Radar(gap_noise_m=0.5, speed_noise_mps=0.2)
SENDER = 7


def beacon(
    position_m: float,
    speed_mps: float,
    step: int,
    *,
    accel_mps2: float = 0.0,
    seq: int | None = None,
    stamp_s: float | None = None,
    vehicle_id: int = SENDER,
) -> Beacon:
    return Beacon(
        vehicle_id=vehicle_id,
        lane=0,
        position_m=position_m,
        speed_mps=speed_mps,
        accel_mps2=accel_mps2,
        length_m=4.88,
        platoon_id=3,
        platoon_index=1,
        role=Role.FOLLOWER,
        seq=step + 1 if seq is None else seq,
        stamp_s=step * DT if stamp_s is None else stamp_s,
        step=step,
    )


def fix(position_m: float, speed_mps: float, step: int, time_s: float | None = None) -> RadarFix:
    return RadarFix(SENDER, position_m, speed_mps, step, step * DT if time_s is None else time_s)


def detector(radar: Radar = RADAR, **plausibility: float) -> Detector:
    return Detector(Plausibility(**plausibility), MODEL, radar)  # type: ignore[arg-type]


def motion(v0: float, accels: list[float], x0: float = 200.0) -> list[tuple[float, float, float]]:
    """(x, v, a) at steps 0..n of a vehicle moved by `integrate` (the engine's scheme) with
    the commands `accels`, each first clipped to the class's bounds and speed cap."""
    x, v = np.array([x0]), np.array([v0])
    out = [(x0, v0, 0.0)]
    for a in accels:
        a = min(max(a, A_MIN), A_HI, (V_MAX - float(v[0])) / DT)
        x, v, eff = integrate(x, v, np.array([a]), DT)
        out.append((float(x[0]), float(v[0]), float(eff[0])))
    return out


# ---- 1. the parameters and the class's bounds ---------------------------------------------------


def test_plausibility_defaults_and_refused_values_name_the_field() -> None:
    p = Plausibility()
    assert p.enabled and p.distrust_s == 10.0 and p.distrust_steps(DT) == 100
    for name, bad in [
        ("position_tolerance_m", -0.1),
        ("radar_position_tolerance_m", math.nan),
        ("radar_speed_tolerance_mps", math.inf),
        ("clock_tolerance_s", -1.0),
        ("distrust_s", 0.0),
        ("enabled", 1),
    ]:
        with pytest.raises(ValueError, match=f"^{name}: "):
            Plausibility(**{name: bad})  # type: ignore[arg-type]


def test_the_bounds_are_eqs_5_and_6_for_any_mass_and_power() -> None:
    # Eq 6 corrected: a_min = -g mu b_e = -9.8066 * 0.6 * 0.85 on the level.
    assert (
        A_MIN == pytest.approx(-9.8066 * 0.6 * 0.85) == min_accel_mps2(MODEL.vehicle, MODEL.road)
    )
    # Eq 5 with eq 1's friction cap p_ta m g mu: a_hi = g p_ta mu = 3.530 m/s2.
    assert pytest.approx(GRAVITY_MPS2 * 0.6 * 0.6) == A_HI
    assert round(A_HI, 4) == 3.5304
    assert pytest.approx(1.07 * 100.0 / 3.6) == V_MAX  # the catch-up speed
    speeds = np.linspace(0.0, 45.0, 200)
    for grade in (-0.06, 0.0, 0.06):
        road = Road(grade=grade)
        bound = Bounds.of(Model(road=road))
        assert bound.max_accel_mps2 == pytest.approx(GRAVITY_MPS2 * (0.36 - grade))
        for mass, power in [(800.0, 400.0), (1495.0, 151.0), (3000.0, 90.0), (600.0, 2000.0)]:
            veh = Vehicle(mass_kg=mass, power_kw=power)
            assert np.all(max_accel_mps2(speeds, veh, road) <= bound.max_accel_mps2 + 1e-12)


def test_reachable_sets_by_the_kinematics() -> None:
    b = -A_MIN  # 5.0013 m/s2
    r = reach(100.0, 20.0, 1.0, 1.0, BOUNDS)  # 1 s on from 20 m/s
    assert r.position_lo_m == pytest.approx(100.0 + 20.0 - b / 2)
    assert r.position_hi_m == pytest.approx(100.0 + 20.0 + A_HI / 2)
    assert (r.speed_lo_mps, r.speed_hi_mps) == pytest.approx((20.0 - b, 20.0 + A_HI))
    r = reach(100.0, 2.0, 1.0, 1.0, BOUNDS)  # stops after 0.4 s, 0.39990 m on, never reverses
    assert r.position_lo_m == pytest.approx(100.0 + 4.0 / (2 * b)) and r.speed_lo_mps == 0.0
    r = reach(100.0, 20.0, -1.0, -1.0, BOUNDS)  # 1 s before: faster (braked) or slower
    assert r.position_lo_m == pytest.approx(100.0 - 20.0 - b / 2)
    assert r.position_hi_m == pytest.approx(100.0 - 20.0 + A_HI / 2)
    assert (r.speed_lo_mps, r.speed_hi_mps) == pytest.approx((20.0 - A_HI, 20.0 + b))
    r = reach(100.0, 1.0, -1.0, -1.0, BOUNDS)  # it may have stood still until it pushed
    assert r.position_hi_m == pytest.approx(100.0 - 1.0 / (2 * A_HI)) and r.speed_lo_mps == 0.0
    # Over [-1, 2] s: positions from the earliest's lowest to the latest's highest.
    r = reach(100.0, 20.0, -1.0, 2.0, BOUNDS)
    assert r.position_lo_m == pytest.approx(80.0 - b / 2)
    assert r.position_hi_m == pytest.approx(140.0 + 2.0 * A_HI)
    assert (r.speed_lo_mps, r.speed_hi_mps) == pytest.approx((20.0 - 2 * b, 20.0 + 2 * A_HI))
    assert reach(5.0, 3.0, 0.0, 0.0, BOUNDS) == type(r)(5.0, 5.0, 3.0, 3.0)


# ---- 2. each check on its lie, the distrust period ----------------------------------------------


def test_each_check_catches_its_lie_and_passes_the_truth() -> None:
    x, v = 300.0, 25.0
    truth = beacon(x + 2 * v * DT, v, 12)
    cases = [
        (beacon(x + v * DT, -0.5, 11), Suspicion.SPEED_BOUND),
        (beacon(x + v * DT, V_MAX + 2.5, 11), Suspicion.SPEED_BOUND),
        (beacon(x + v * DT, v, 11, accel_mps2=A_MIN - 0.1), Suspicion.ACCEL_BOUND),
        (beacon(x + v * DT, v, 11, accel_mps2=A_HI + 0.1), Suspicion.ACCEL_BOUND),
        (beacon(x + v * DT + 0.2, v, 11), Suspicion.CONTINUITY),  # > a_hi dt^2/2 + 0.1 on
        (beacon(x + v * DT - 0.2, v, 11), Suspicion.CONTINUITY),
        (beacon(x + v * DT, v + 0.5, 11), Suspicion.CONTINUITY),  # > a_hi dt + 0.1 faster
        (beacon(math.nan, v, 11), Suspicion.CONTINUITY),
    ]
    for lie, why in cases:
        d = detector()
        assert d.judge(beacon(x, v, 10), 10, fix(x, v, 10)) is None
        assert d.judge(lie, 11) is why, lie
        assert d.judge(truth, 12) is None  # continuity against the last accepted one
    # The radar: noise bound 0.5 m + tolerance 0.1 m; 0.2 m/s + 0.1 m/s.
    for radar_x, radar_v, why in [
        (x + 0.61, v, Suspicion.RADAR_POSITION),
        (x - 0.61, v, Suspicion.RADAR_POSITION),
        (x, v + 0.31, Suspicion.RADAR_SPEED),
        (x, v - 0.31, Suspicion.RADAR_SPEED),
        (x + 0.59, v - 0.29, None),
    ]:
        assert detector().judge(beacon(x, v, 10), 10, fix(radar_x, radar_v, 10)) is why
    # Another sender's fix is not compared.
    other = RadarFix(SENDER + 1, x + 50.0, v, 10, 1.0)
    assert detector().judge(beacon(x, v, 10), 10, other) is None


def test_a_distrust_lasts_distrust_s_after_the_last_lie_and_is_one_detection() -> None:
    d = detector()
    assert d.judge(beacon(100.0, 20.0, 0), 0) is None and not d.distrusts(SENDER, 0)
    assert d.judge(beacon(100.0, 50.0, 1), 1) is Suspicion.SPEED_BOUND
    assert [d.distrusts(SENDER, k) for k in (1, 100, 101)] == [True, True, False]
    assert d.distrusted(50) == SENDER and d.distrusted(101) == 0
    assert d.judge(beacon(104.0, 20.0, 2), 2) is None  # plausible again: still distrusted
    assert d.distrusts(SENDER, 2)
    assert d.judge(beacon(110.0, 60.0, 30), 30) is Suspicion.SPEED_BOUND  # extends it
    assert d.distrusts(SENDER, 129) and not d.distrusts(SENDER, 130)
    assert d.detections == [(SENDER, 1, "speed_bound")]  # one episode
    rec = d.record(SENDER)
    assert rec is not None and rec.first_detected_step == 1 and rec.implausible == 2
    assert d.judge(beacon(400.0, 20.0, 200), 200, fix(400.0, 30.0, 200)) is Suspicion.RADAR_SPEED
    assert d.detections[-1] == (SENDER, 200, "radar_speed")  # a new episode


def test_equivocation_and_a_repeated_beacon() -> None:
    d = detector()
    b = beacon(100.0, 20.0, 5)
    assert d.judge(b, 5) is None and d.judge(b, 6) is None  # the same beacon again: not judged
    assert d.judge(replace(b, position_m=100.5), 6) is Suspicion.EQUIVOCATION
    rt = detector()  # real time: one seq, two states
    b = beacon(100.0, 20.0, 5, seq=40)
    assert rt.judge(b, 40, realtime=True) is None
    assert (
        rt.judge(replace(b, step=6, speed_mps=20.1), 41, realtime=True) is Suspicion.EQUIVOCATION
    )
    assert detector().equivocation(SENDER, 3) is Suspicion.EQUIVOCATION


def test_memory_is_bounded_and_a_disabled_detector_trusts_everything() -> None:
    d = detector()
    for sender in range(1, 3 * MAX_SENDERS):
        d.judge(beacon(10.0 * sender, 20.0, 0, vehicle_id=sender), 0)
    kept = [sender for sender in range(1, 3 * MAX_SENDERS) if d.record(sender) is not None]
    assert kept == list(range(2 * MAX_SENDERS, 3 * MAX_SENDERS))  # the latest ones
    off = detector(enabled=False)  # type: ignore[arg-type]
    assert off.judge(beacon(0.0, -5.0, 0), 0) is None and off.equivocation(SENDER, 0) is None
    assert not off.distrusts(SENDER, 0) and off.detections == []


# ---- 3. no honest beacon stream raises a suspicion ----------------------------------------------

accels = st.lists(st.floats(A_MIN - 1.0, A_HI + 1.0), min_size=2, max_size=80)
unit = st.floats(-1.0, 1.0)


@settings(max_examples=300, deadline=None)
@given(
    v0=st.floats(0.0, V_MAX),
    commands=accels,
    heard=st.lists(st.booleans(), min_size=80, max_size=80),
    noise=st.lists(st.tuples(unit, unit), min_size=80, max_size=80),
    bounds=st.tuples(st.floats(0.0, 2.0), st.floats(0.0, 1.0)),
)
def test_an_honest_lockstep_stream_never_raises_a_suspicion(
    v0: float,
    commands: list[float],
    heard: list[bool],
    noise: list[tuple[float, float]],
    bounds: tuple[float, float],
) -> None:
    """Motion within eqs 5-6 and the cap, some beacons lost, radar noise anywhere in its bound
    (its extremes included): the beacon of step k against the reading of step k."""
    radar = Radar(*bounds)
    d = detector(radar)
    for k, (x, v, a) in enumerate(motion(v0, commands)):
        if not heard[k]:
            continue
        e_x, e_v = noise[k][0] * radar.gap_noise_m, noise[k][1] * radar.speed_noise_mps
        seen = fix(x + e_x, max(v + e_v, 0.0), k)
        assert d.judge(beacon(x, v, k, accel_mps2=a), k, seen) is None, k
    assert d.detections == [] and not d.distrusts(SENDER, len(commands))


@settings(max_examples=300, deadline=None)
@given(
    v0=st.floats(0.0, V_MAX),
    commands=accels,
    jitter=st.lists(unit, min_size=81, max_size=81),
    world=st.lists(
        st.tuples(st.integers(-2, 0), st.floats(0.0, 1.0), unit, unit), min_size=81, max_size=81
    ),
    c=st.sampled_from([0.05, 0.2]),
)
def test_an_honest_real_time_stream_never_raises_a_suspicion(
    v0: float,
    commands: list[float],
    jitter: list[float],
    world: list[tuple[int, float, float, float]],
    c: float,
) -> None:
    """Real time under the module's assumptions: each stamp within c/2 of its state's time, the
    world's sensing its beacon of up to 2 steps before (or this one), at most c old, dead
    reckoned (`agents.world.dead_reckon`) to the sensing's stamp, plus the radar's noise."""
    d = detector(RADAR, clock_tolerance_s=c)
    states = motion(v0, commands)
    beacons = [
        beacon(x, v, k, accel_mps2=a, stamp_s=k * DT + 0.5 * c * jitter[k], seq=k + 1)
        for k, (x, v, a) in enumerate(states)
    ]
    for k, b in enumerate(beacons):
        back, age, e_x, e_v = world[k]
        used = beacons[max(k + back, 0)]
        at_s = used.stamp_s + age * c
        state = dead_reckon(used, at_s)
        sensed = fix(state.position_m + e_x * 0.5, max(state.speed_mps + e_v * 0.2, 0.0), k, at_s)
        assert d.judge(b, k, sensed, realtime=True) is None, k
    assert d.detections == []


# ---- 4. every lie class is caught within a bounded number of steps ------------------------------

#: A leader that cruises at 25 m/s, brakes at 2 m/s2 from step 20 and speeds up again from 60.
LEADER = motion(25.0, [0.0] * 20 + [-2.0] * 40 + [1.0] * 40)
LIE_FROM = 30
Lie = Callable[[int, np.random.Generator], tuple[float, float, float]]


def _true(k: int) -> tuple[float, float, float]:
    return LEADER[k]


LIES: dict[str, tuple[Lie, int]] = {  # the lie at step k, and the steps it may take to catch
    "constant position": (lambda k, r: (LEADER[LIE_FROM - 1][0], *_true(k)[1:]), 1),
    "position offset +3 m": (lambda k, r: (_true(k)[0] + 3.0, *_true(k)[1:]), 1),
    "position offset -3 m": (lambda k, r: (_true(k)[0] - 3.0, *_true(k)[1:]), 1),
    "random position": (lambda k, r: (_true(k)[0] + r.uniform(-50, 50), *_true(k)[1:]), 5),
    # the radar alone: 0.2 (i + 1) m/s off at lie i, > 2 x 0.2 noise + 0.1 from i = 2 on
    "constant speed": (lambda k, r: (_true(k)[0], LEADER[LIE_FROM - 1][1], _true(k)[2]), 3),
    "speed offset +2 m/s": (lambda k, r: (_true(k)[0], _true(k)[1] + 2.0, _true(k)[2]), 1),
    "random speed": (lambda k, r: (_true(k)[0], r.uniform(0, 40), _true(k)[2]), 5),
    "eventual stop": (lambda k, r: (LEADER[LIE_FROM][0], 0.0, 0.0), 1),
    "replay of 2 s ago": (lambda k, r: LEADER[k - 20], 1),
    "replay of 0.5 s ago": (lambda k, r: LEADER[k - 5], 1),
}


@pytest.mark.parametrize("name", sorted(LIES))
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31), noise=st.lists(st.tuples(unit, unit), min_size=101, max_size=101)
)
def test_each_lie_class_is_caught_within_its_bound_then_distrusted(
    name: str, seed: int, noise: list[tuple[float, float]]
) -> None:
    lie, within = LIES[name]
    rng = np.random.default_rng(seed)
    d = detector()
    caught = None
    for k in range(len(LEADER)):
        x, v, a = LEADER[k]
        sensed = fix(x + 0.5 * noise[k][0], max(v + 0.2 * noise[k][1], 0.0), k)
        said = lie(k, rng) if k >= LIE_FROM else (x, v, a)
        verdict = d.judge(beacon(*said[:2], k, accel_mps2=said[2]), k, sensed)
        if k < LIE_FROM:
            assert verdict is None
        elif caught is None and verdict is not None:
            caught = k
        if caught is not None:
            assert d.distrusts(SENDER, k) and d.distrusted(k) == SENDER
    assert caught is not None and caught - LIE_FROM < within, (name, caught)
    assert len(d.detections) == 1 and d.detections[0][:2] == (SENDER, caught)


# ---- 5. the cap: no lie gives more room than the radar allows -----------------------------------

W = Degradation().window_steps(DT)
B = -A_MIN


def perceive_window(
    x: list[float],
    v: list[float],
    own_m: float,
    radar_m: float,
    radar_mps: float,
    radar: Radar,
    heard_from: int = 0,
) -> tuple[float, float, int]:
    """`perceive` of one CAV (perfect channel) with the guard's B: ages 0..W-1 of the vehicle
    ahead, the newest `heard_from` of them lost."""
    cand = Candidates(
        np.array([[age >= heard_from for age in range(W)]]),
        np.array([x]),
        np.array([v]),
        np.zeros((1, W)),
        np.full((1, W), 30.0),
    )
    p = perceive(
        Channel(), radar, Degradation(), 1, 100, DT, np.array([2]), np.array([1]),
        np.array([True]), cand, np.zeros(1, np.int64), np.zeros(1, np.int64),
        np.full(1, -1), np.array([own_m]), np.array([radar_m]), np.array([radar_mps]),
        np.zeros(1), max_decel_mps2=B,
    )  # fmt: skip
    return float(p.spacing_m[0]), float(p.ahead_speed_mps[0]), int(p.used_age[0])


@settings(max_examples=400, deadline=None)
@given(
    truth=st.tuples(st.floats(5.0, 200.0), st.floats(0.0, V_MAX)),
    noise=st.tuples(st.floats(0.0, 2.0), st.floats(0.0, 1.0), unit, unit),
    lie=st.tuples(st.floats(-50.0, 500.0), st.floats(0.0, 80.0)),
)
def test_no_lie_gives_the_controller_more_room_than_the_radar_allows(
    truth: tuple[float, float], noise: tuple[float, float, float, float], lie: tuple[float, float]
) -> None:
    s_true, v_true = truth
    radar = Radar(noise[0], noise[1])
    s_read, v_read = s_true + noise[2] * noise[0], max(v_true + noise[3] * noise[1], 0.0)
    own, x, v = 1000.0, [1000.0 + lie[0]] * W, [lie[1]] * W
    said = x[0] - own  # the spacing the lie claims
    spacing, speed, age = perceive_window(x, v, own, s_read, v_read, radar)
    assert age == 0
    top_s, top_v = s_read + radar.gap_noise_m + 1e-6, v_read + radar.speed_noise_mps + 1e-6
    assert spacing <= min(said, top_s + 1e-9) and speed <= lie[1]  # never more than claimed
    room = spacing + speed**2 / (2 * B)  # what the guard reads (`safe_speed_mps`)
    assert room <= top_s + top_v**2 / (2 * B) + 1e-9
    if said < top_s - 1e-9 and said + lie[1] ** 2 / (2 * B) < top_s + top_v**2 / (2 * B) - 1e-9:
        assert (spacing, speed) == (said, lie[1])  # within the radar's allowance: as claimed
    # With a perfect radar the room read never exceeds the truth's.
    spacing, speed, _ = perceive_window(x, v, own, s_true, v_true, Radar())
    assert spacing + speed**2 / (2 * B) <= s_true + v_true**2 / (2 * B) + 1e-5


@settings(max_examples=300, deadline=None)
@given(
    v0=st.floats(0.0, V_MAX),
    commands=st.lists(st.floats(A_MIN, A_HI), min_size=W, max_size=W),
    lost=st.integers(0, W - 1),
    noise=st.tuples(st.floats(0.0, 2.0), st.floats(0.0, 1.0), unit, unit),
)
def test_the_cap_never_binds_on_an_honest_beacon_fresh_or_stale(
    v0: float, commands: list[float], lost: int, noise: tuple[float, float, float, float]
) -> None:
    """The vehicle ahead's last W states (ages 0..W-1), the newest `lost` of them lost: the one
    used is exactly as beaconed, though it is older and, braking, faster than now."""
    states = motion(v0, commands)[::-1][:W]  # age 0 first
    own = states[0][0] - 20.0
    radar = Radar(noise[0], noise[1])
    s_read = states[0][0] - own + noise[2] * noise[0]
    v_read = max(states[0][1] + noise[3] * noise[1], 0.0)
    x, v = [s[0] for s in states], [s[1] for s in states]
    spacing, speed, age = perceive_window(x, v, own, s_read, v_read, radar, lost)
    assert age == lost
    assert spacing == states[lost][0] - own and speed == states[lost][1]
