"""The V2V channel, the radar, graceful degradation and the engine's V2V path, against figures
derived independently of the code: the statistics of a uniform hash, of Bernoulli loss and of
a two-state Gilbert-Elliott chain; beacon rate, latency and range by hand; the radar's bounded
noise; the perception and mode ladder of `platoon.behaviour.degradation`; and, in the engine, a
general path that equals the fast one, and no collision under any channel, radar and
drivetrain."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from platoon.behaviour.degradation import Candidates, Degradation, Perception, perceive
from platoon.behaviour.formation import FormationState, update_formation
from platoon.behaviour.guard import FAR_SPACING_M
from platoon.comms.channel import BURST, LATENCY, LOSS, RADAR_GAP, Channel, V2vCounts, draw
from platoon.comms.radar import Radar
from platoon.engine import Demand, Incident, Simulation, V2x, single_lane
from platoon.model.params import Model, Vehicle
from platoon.types import LinkMode, Role

DT = 0.1
COOP, RADAR = int(LinkMode.COOPERATIVE), int(LinkMode.RADAR)


def ids(*values: int) -> np.ndarray:
    return np.array(values, np.int64)


# ---- 1. draw ----------------------------------------------------------------------------------


def test_draw_is_a_pure_function_of_its_keys_whatever_the_shape_or_order() -> None:
    a, b, c = np.meshgrid(np.arange(7), np.arange(-3, 5), np.arange(0, 60, 7), indexing="ij")
    grid = draw(11, LOSS, a, b, c)
    assert grid.shape == a.shape
    one_by_one = [
        float(draw(11, LOSS, int(x), int(y), int(z))[0])
        for x, y, z in zip(a.ravel(), b.ravel(), c.ravel(), strict=True)
    ]
    assert grid.ravel().tolist() == one_by_one
    # Broadcast arrays (a column against a row) give the same numbers as the full grid.
    broadcast = draw(11, LOSS, np.arange(7)[:, None, None], b[:1, :, :1], c[:1, :1, :])
    assert np.array_equal(broadcast, grid)
    # Any order of the keys: the numbers move with their keys.
    perm = np.random.default_rng(0).permutation(a.size)
    shuffled = draw(11, LOSS, a.ravel()[perm], b.ravel()[perm], c.ravel()[perm])
    assert np.array_equal(shuffled, grid.ravel()[perm])
    assert np.array_equal(draw(11, LOSS, a, b, c), grid)  # and again: no hidden state


def test_draw_differs_between_seeds_streams_and_keys() -> None:
    k = np.arange(4, 5004)  # not 3: (3, 3) swapped is the same key
    base = draw(1, LOSS, k, 3, 9)
    others = {
        "seed": draw(2, LOSS, k, 3, 9),
        "stream": draw(1, LATENCY, k, 3, 9),
        "stream burst": draw(1, BURST, k, 3, 9),
        "key b": draw(1, LOSS, k, 4, 9),
        "key c": draw(1, LOSS, k, 3, 10),
        "keys swapped": draw(1, LOSS, 3, k, 9),
    }
    for name, other in others.items():
        assert np.count_nonzero(base == other) == 0, name
        # Independent uniforms: correlation ~ N(0, 1/n), |r| < 4 / sqrt(n) = 0.057.
        assert abs(np.corrcoef(base, other)[0, 1]) < 4.0 / math.sqrt(k.size), name


def test_draw_is_uniform_on_the_unit_interval() -> None:
    n = 400_000
    u = draw(7, LOSS, np.arange(n) % 997, np.arange(n) // 997, 5)
    assert u.min() >= 0.0 and u.max() < 1.0
    assert u.mean() == pytest.approx(0.5, abs=0.01)
    assert u.var() == pytest.approx(1.0 / 12.0, abs=0.001)
    # Chi-square over 50 equal bins: df = 49, P(chi2 > 85.35) = 0.001.
    counts = np.bincount((u * 50).astype(np.int64), minlength=50)
    expected = n / 50
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    assert chi2 < 85.35
    # Kolmogorov-Smirnov: D sqrt(n) < 1.95 at alpha = 0.001.
    s = np.sort(u)
    i = np.arange(1, n + 1)
    d = max(float(np.max(i / n - s)), float(np.max(s - (i - 1) / n)))
    assert d * math.sqrt(n) < 1.95


# ---- 2. Bernoulli loss ------------------------------------------------------------------------


def all_links(n_send: int = 40, n_recv: int = 40, n_steps: int = 150) -> tuple[np.ndarray, ...]:
    s, r, j = np.meshgrid(
        np.arange(1, n_send + 1), np.arange(100, 100 + n_recv), np.arange(n_steps), indexing="ij"
    )
    return s.ravel(), r.ravel(), j.ravel()


@pytest.mark.parametrize("p", [0.1, 0.5, 0.9])
def test_bernoulli_loss_delivers_one_minus_p(p: float) -> None:
    s, r, j = all_links()
    n = s.size
    got = Channel(loss=p).arrives(3, DT, s, r, j, np.zeros(n), np.zeros(n, np.int64))
    sigma = math.sqrt(p * (1 - p) / n)
    assert abs(got.mean() - (1 - p)) < 3 * sigma


def test_no_loss_delivers_all_and_total_loss_none() -> None:
    s, r, j = all_links(10, 10, 50)
    zeros, bits = np.zeros(s.size), np.zeros(s.size, np.int64)
    assert Channel(loss=0.0).arrives(3, DT, s, r, j, zeros, bits).all()
    assert not Channel(loss=1.0).arrives(3, DT, s, r, j, zeros, bits).any()


# ---- 3. Gilbert-Elliott burst loss -------------------------------------------------------------


def burst_run(a: float, b: float, receivers: int, steps: int) -> np.ndarray:
    """Each receiver's state (True: bad) step by step, from bit 0 of its history."""
    ch = Channel(burst_enter=a, burst_exit=b, loss=0.0, burst_loss=1.0)
    r = np.arange(1, receivers + 1, dtype=np.int64)
    bits = np.zeros(receivers, np.int64)
    states = np.zeros((steps, receivers), bool)
    for k in range(steps):
        bits = ch.advance_burst(5, r, k, bits)
        states[k] = (bits & 1) == 1
    return states


@pytest.mark.parametrize(("a", "b"), [(0.05, 0.2), (0.01, 0.5), (0.1, 0.1)])
def test_gilbert_elliott_stationary_bad_fraction_and_mean_burst(a: float, b: float) -> None:
    states = burst_run(a, b, 300, 4000)[200:]  # after a burn-in of 200 steps
    assert states.mean() == pytest.approx(a / (a + b), rel=0.04)
    # Mean length of a bad spell (geometric, 1 / b): bad steps per spell begun.
    x = states.astype(np.int8)
    spells = np.count_nonzero(np.diff(x, axis=0) == 1) + np.count_nonzero(x[0])
    assert np.count_nonzero(x) / spells == pytest.approx(1.0 / b, rel=0.04)


def test_a_receiver_starts_good_and_leaves_it_with_burst_enter() -> None:
    ch = Channel(burst_enter=0.1, burst_exit=0.1)
    r = np.arange(1, 20_001, dtype=np.int64)
    first = ch.advance_burst(9, r, 0, np.zeros(r.size, np.int64))
    # From good, the first step is bad with P = a = 0.1 (not the stationary 0.5).
    sigma = math.sqrt(0.1 * 0.9 / r.size)
    assert abs(float((first & 1).mean()) - 0.1) < 3 * sigma
    assert np.all(first >> 1 == 0)  # nothing before it was bad
    # Without bursts the history never changes: every receiver stays good.
    calm = Channel(burst_enter=0.0)
    assert np.all(calm.advance_burst(9, r, 0, np.zeros(r.size, np.int64)) == 0)


def test_the_burst_history_keeps_past_states_and_drops_every_beacon_of_a_bad_spell() -> None:
    ch = Channel(burst_enter=0.1, burst_exit=0.3, loss=0.0, burst_loss=1.0)
    r = np.arange(1, 51, dtype=np.int64)
    bits = np.zeros(r.size, np.int64)
    history = []
    for k in range(80):
        bits = ch.advance_burst(4, r, k, bits)
        history.append((bits & 1) == 1)
    for d in range(40):  # bit d: the state d steps ago
        assert np.array_equal(((bits >> d) & 1) == 1, history[-1 - d]), d
    # A beacon sent d steps ago is lost exactly when its receiver was bad then, from any sender.
    now = 79
    for sender in (3, 77):
        for d in range(10):
            got = ch.arrives(
                4,
                DT,
                np.full(r.size, sender),
                r,
                np.full(r.size, now - d),
                np.zeros(r.size),
                bits,
                now_step=now,
            )
            assert np.array_equal(got, ~history[-1 - d]), (sender, d)


# ---- 4. rate ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("rate_hz", "period"), [(10.0, 1), (5.0, 2), (3.0, 3), (2.0, 5), (1.0, 10)]
)
def test_each_sender_transmits_once_a_period_staggered_by_id(rate_hz: float, period: int) -> None:
    ch = Channel(rate_hz=rate_hz)
    assert ch.period_steps(DT) == period
    steps = np.arange(20 * period)
    first = {}
    for sender in range(1, 8):
        sent = ch.transmitted(np.int64(sender), steps, DT)
        on = np.flatnonzero(sent)
        assert on.size == 20
        assert np.all(np.diff(on) == period)
        first[sender] = int(on[0])
        assert first[sender] == (-sender) % period  # staggered by id
    if period > 1:
        assert first[1] != first[2]
    else:
        assert set(first.values()) == {0}  # 10 Hz at 0.1 s: every sender every step


# ---- 5. latency -------------------------------------------------------------------------------


def test_a_beacon_is_usable_after_the_whole_steps_of_its_latency() -> None:
    s, r, d = ids(4), ids(5), np.zeros(1)
    bits = np.zeros(1, np.int64)
    ch = Channel(latency_s=0.25)
    assert ch.latency_steps(1, DT, s, r, ids(10))[0] == 3  # ceil(2.5)
    assert not ch.arrives(1, DT, s, r, ids(10), d, bits, now_step=12)[0]
    assert ch.arrives(1, DT, s, r, ids(10), d, bits, now_step=13)[0]
    for k in range(6):  # whole multiples of the step stay whole (no float creep to k + 1)
        assert Channel(latency_s=k * DT).latency_steps(1, DT, s, r, ids(10))[0] == k


def test_jitter_spreads_the_latency_uniformly_over_its_interval() -> None:
    ch = Channel(latency_s=0.1, jitter_s=0.2)
    s, r, j = all_links(20, 20, 50)
    steps = ch.latency_steps(2, DT, s, r, j)
    # ceil((0.1 + 0.2 u) / 0.1) = ceil(1 + 2u): 2 for u <= 0.5, 3 above (1 only at u = 0).
    assert steps.min() >= math.ceil(0.1 / DT - 1e-9)
    assert steps.max() <= math.ceil(0.3 / DT - 1e-9)
    sigma = math.sqrt(0.25 / s.size)
    assert abs(float(np.mean(steps == 3)) - 0.5) < 3 * sigma
    assert float(np.mean(steps == 1)) < 1e-3


# ---- 6. range ---------------------------------------------------------------------------------


def test_a_receiver_beyond_range_hears_nothing() -> None:
    ch = Channel(range_m=300.0)
    n = 5
    got = ch.arrives(
        1,
        DT,
        np.arange(1, n + 1),
        np.arange(10, 10 + n),
        np.full(n, 7),
        np.array([0.0, 150.0, 300.0, 300.001, 5000.0]),
        np.zeros(n, np.int64),
    )
    assert got.tolist() == [True, True, True, False, False]


# ---- 7. radar ---------------------------------------------------------------------------------


def test_radar_readings_stay_within_their_bounds_and_fill_them() -> None:
    radar = Radar(gap_noise_m=0.8, speed_noise_mps=0.3)
    n = 20_000
    vid = np.arange(1, n + 1, dtype=np.int64)
    spacing, speed = np.full(n, 40.0), np.full(n, 20.0)
    x, v = radar.reading(3, vid, 17, spacing, speed)
    assert np.all(np.abs(x - spacing) <= 0.8 + 1e-12)
    assert np.all(np.abs(v - speed) <= 0.3 + 1e-12)
    # Uniform on [-b, b]: mean 0 (se b / sqrt(3 n)), extremes near +-b.
    assert abs(float((x - spacing).mean())) < 3 * 0.8 / math.sqrt(3 * n)
    assert (x - spacing).min() < -0.79 and (x - spacing).max() > 0.79
    assert (v - speed).min() < -0.29 and (v - speed).max() > 0.29
    # Another step draws other noise; the same step the same.
    assert not np.array_equal(radar.reading(3, vid, 18, spacing, speed)[0], x)
    assert np.array_equal(radar.reading(3, vid, 17, spacing, speed)[0], x)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    step=st.integers(0, 10**6),
    gap_noise=st.floats(0.0, 3.0),
    speed_noise=st.floats(0.0, 2.0),
    spacing=st.lists(st.floats(0.0, 1000.0), min_size=1, max_size=20),
    speed=st.floats(0.0, 45.0),
)
def test_the_radar_worst_case_never_exceeds_the_truth(
    seed: int, step: int, gap_noise: float, speed_noise: float, spacing: list[float], speed: float
) -> None:
    radar = Radar(gap_noise, speed_noise)
    truth_x = np.array(spacing)
    truth_v = np.full(truth_x.size, speed)
    vid = np.arange(1, truth_x.size + 1, dtype=np.int64)
    x, v = radar.reading(seed, vid, step, truth_x, truth_v)
    assert np.all(np.abs(x - truth_x) <= gap_noise * (1 + 1e-12) + 1e-12)
    assert np.all(np.abs(v - truth_v) <= speed_noise * (1 + 1e-12) + 1e-12)
    wx, wv = radar.worst_case(x, v)
    assert np.all(wx <= truth_x + 1e-9)
    assert np.all(wv <= truth_v + 1e-9)
    assert np.all(wv >= 0.0)


def test_nothing_ahead_passes_the_radar_untouched_and_a_perfect_radar_changes_nothing() -> None:
    radar = Radar(gap_noise_m=1.0, speed_noise_mps=0.5)
    spacing = np.array([FAR_SPACING_M, 30.0])
    speed = np.array([22.0, 22.0])
    x, v = radar.reading(1, ids(1, 2), 5, spacing, speed)
    assert x[0] == FAR_SPACING_M and v[0] == 22.0
    assert x[1] != 30.0  # the one seen is measured with noise
    wx, wv = radar.worst_case(x, v)
    assert wx[0] == FAR_SPACING_M and wv[0] == 22.0
    assert wx[1] == pytest.approx(x[1] - 1.0) and wv[1] == pytest.approx(v[1] - 0.5)
    perfect = Radar()
    assert perfect.perfect and not radar.perfect
    for out in (
        perfect.reading(1, ids(1, 2), 5, spacing, speed),
        perfect.worst_case(spacing, speed),
    ):
        assert np.array_equal(out[0], spacing) and np.array_equal(out[1], speed)
    # The noise is the RADAR_GAP draw scaled to [-b, b] (so world and engine agree).
    u = draw(1, RADAR_GAP, ids(2), 5, 0)[0]
    assert x[1] == pytest.approx(30.0 + (2 * u - 1) * 1.0)


# ---- 8. perceive ------------------------------------------------------------------------------

WINDOW = Degradation().window_steps(DT)


def test_the_degradation_windows_in_steps() -> None:
    assert WINDOW == 6  # ages 0..5: 0.5 s of beacons
    assert Degradation().recover_steps(DT) == 10  # 1.0 s
    assert Degradation(fresh_s=0.3).window_steps(DT) == 4
    assert Degradation(recover_s=0.25).recover_steps(DT) == 3


def moving_ahead(n: int, x0: float = 150.0, v: float = 25.0, a: float = 0.4) -> Candidates:
    """Beacons of a vehicle ahead at constant speed v, age k at x0 - v k dt, 30 m ahead."""
    age = np.arange(WINDOW)
    x = np.tile(x0 - v * DT * age, (n, 1))
    return Candidates(
        present=np.ones((n, WINDOW), bool),
        position_m=x,
        speed_mps=np.tile(v - 0.1 * age, (n, 1)),
        accel_mps2=np.tile(a + 0.01 * age, (n, 1)),
        distance_m=np.full((n, WINDOW), 30.0),
    )


def run_perceive(
    candidates: Candidates,
    *,
    channel: Channel | None = None,
    radar: Radar | None = None,
    step: int = 100,
    connected: list[bool] | None = None,
    sender: list[int] | None = None,
    mode: list[int] | None = None,
    fresh_since: list[int] | None = None,
    seed: int = 1,
) -> Perception:
    n = candidates.present.shape[0]
    return perceive(
        channel or Channel(),
        radar or Radar(gap_noise_m=0.5, speed_noise_mps=0.2),
        Degradation(),
        seed,
        step,
        DT,
        np.arange(101, 101 + n, dtype=np.int64),
        np.array(sender or list(range(1, n + 1)), np.int64),
        np.array(connected or [True] * n),
        candidates,
        np.zeros(n, np.int64),
        np.array(mode or [COOP] * n, np.int64),
        np.array(fresh_since or [-1] * n, np.int64),
        np.full(n, 120.0),  # own position: 30 m behind the newest beacon
        np.full(n, 31.0),  # radar spacing
        np.full(n, 24.5),  # radar speed ahead
        np.full(n, -0.7),  # tracker's acceleration ahead
    )


def test_a_fresh_beacon_drives_cooperative_control() -> None:
    p = run_perceive(moving_ahead(1))
    assert p.spacing_m[0] == pytest.approx(30.0)
    assert p.ahead_speed_mps[0] == 25.0 and p.ahead_accel_mps2[0] == 0.4
    assert p.mode.tolist() == [COOP] and p.used_age.tolist() == [0]
    assert not p.radar_control[0]
    assert (p.sent, p.delivered) == (1, 1)


def test_every_beacon_lost_degrades_to_the_radar_worst_case_at_once() -> None:
    p = run_perceive(moving_ahead(1), channel=Channel(loss=1.0))
    assert p.mode.tolist() == [RADAR] and p.radar_control.tolist() == [True]
    assert p.spacing_m[0] == pytest.approx(31.0 - 0.5)  # reading - gap bound
    assert p.ahead_speed_mps[0] == pytest.approx(24.5 - 0.2)  # reading - speed bound
    assert p.ahead_accel_mps2[0] == -0.7  # the tracker's, passed through
    assert p.used_age.tolist() == [-1] and p.fresh_since.tolist() == [-1]
    assert (p.sent, p.delivered) == (1, 0)


def stale(c: Candidates) -> Candidates:
    """The same beacons, all from beyond the radio's range (lost)."""
    return Candidates(c.present, c.position_m, c.speed_mps, c.accel_mps2, c.distance_m + 1e6)


def ladder(fresh: list[bool]) -> list[int]:
    """The mode after each step from COOPERATIVE, fresh or stale V2V step by step."""
    ch = Channel(range_m=500.0)
    mode, since, modes = [COOP], [-1], []
    for k, ok in enumerate(fresh):
        c = moving_ahead(1)
        p = run_perceive(
            c if ok else stale(c), channel=ch, step=200 + k, mode=mode, fresh_since=since
        )
        mode, since = p.mode.tolist(), p.fresh_since.tolist()
        modes.append(mode[0])
        if mode[0] == RADAR and ok:
            assert since[0] >= 0
    return modes


def test_recovery_takes_recover_s_of_fresh_data_in_a_row() -> None:
    r = Degradation().recover_steps(DT)  # 10 steps = recover_s = 1.0 s
    # Step 0 stale: RADAR at once. Fresh from step 1: at step 1 + r the data have been fresh
    # for r dt = recover_s (steps 1 and 1 + r both fresh), and not before.
    modes = ladder([False] + [True] * (r + 3))
    assert modes[0] == RADAR
    assert modes[1 : 1 + r] == [RADAR] * r
    assert modes[1 + r :] == [COOP] * 3


def test_one_stale_step_restarts_the_recovery() -> None:
    r = Degradation().recover_steps(DT)
    pattern = [False] + [True] * (r - 2) + [False] + [True] * (r + 2)
    modes = ladder(pattern)
    restart = r  # index of the first fresh step after the stale one
    assert modes[: restart + r] == [RADAR] * (restart + r)  # the first r - 2 steps did not count
    assert modes[restart + r :] == [COOP] * 2


def test_behind_an_unconnected_vehicle_the_radar_drives_and_the_mode_is_kept() -> None:
    c = moving_ahead(3)
    p = run_perceive(
        c,
        sender=[0, 0, 7],
        connected=[False] * 3,
        mode=[COOP, RADAR, RADAR],
        fresh_since=[-1, 5, 5],
    )
    assert p.mode.tolist() == [COOP, RADAR, RADAR]
    assert p.fresh_since.tolist() == [-1, -1, -1]  # no recovery without a link
    assert p.spacing_m.tolist() == pytest.approx([30.5] * 3)  # the radar's worst case
    assert p.used_age.tolist() == [-1] * 3 and not p.radar_control.any()
    assert (p.sent, p.delivered) == (0, 0)


def test_other_modes_are_kept_whatever_the_link() -> None:
    c = moving_ahead(2)
    for channel in (Channel(), Channel(loss=1.0)):
        p = run_perceive(
            c, channel=channel, mode=[int(LinkMode.SAFE_STOP), int(LinkMode.FALLBACK)]
        )
        assert p.mode.tolist() == [int(LinkMode.SAFE_STOP), int(LinkMode.FALLBACK)]
        assert not p.radar_control.any()


def test_the_newest_delivered_beacon_is_used() -> None:
    c = moving_ahead(3)
    # Receiver 1: age 0 out of range, age 1 in: age 1. Receiver 2: only age 4 in range.
    # Receiver 3: all in range: age 0.
    c.distance_m[0, 0] = 800.0
    c.distance_m[1, :] = 800.0
    c.distance_m[1, 4] = 100.0
    p = run_perceive(c, channel=Channel(range_m=500.0))
    assert p.used_age.tolist() == [1, 4, 0]
    age = np.array([1, 4, 0])
    assert p.spacing_m.tolist() == pytest.approx((150.0 - 2.5 * age - 120.0).tolist())
    assert p.ahead_speed_mps.tolist() == pytest.approx((25.0 - 0.1 * age).tolist())
    assert p.mode.tolist() == [COOP] * 3  # within the window: fresh
    # Latency 0.25 s: ages 0-2 have not arrived yet (ceil 2.5 = 3 steps).
    late = run_perceive(moving_ahead(1), channel=Channel(latency_s=0.25))
    assert late.used_age.tolist() == [3] and late.mode.tolist() == [COOP]
    assert late.spacing_m[0] == pytest.approx(30.0 - 3 * 2.5)
    # Latency beyond the window (0.6 s = 6 steps, ages 0..5 kept): stale, radar.
    assert run_perceive(moving_ahead(1), channel=Channel(latency_s=0.6)).mode.tolist() == [RADAR]


def test_with_bernoulli_loss_the_first_age_not_lost_is_chosen() -> None:
    ch, seed, step, n = Channel(loss=0.5), 8, 300, 40
    p = run_perceive(moving_ahead(n), channel=ch, step=step, seed=seed)
    sender = np.arange(1, n + 1)[:, None]
    receiver = np.arange(101, 101 + n)[:, None]
    kept = draw(seed, LOSS, sender, receiver, step - np.arange(WINDOW)[None, :]) >= 0.5
    expected = np.where(kept.any(axis=1), np.argmax(kept, axis=1), -1)
    assert p.used_age.tolist() == expected.tolist()
    assert set(expected.tolist()) >= {0, 1}  # the sample has both (age 0 lost in about half)


def test_v2v_counts_add_merge_and_round_trip() -> None:
    a = V2vCounts()
    a.add(10, 7, ids(0, 0, 1, 3))
    b = V2vCounts()
    b.add(4, 4, ids(0, 2))
    a.merge(b)
    assert (a.sent, a.delivered, a.dropped) == (14, 11, 3)
    assert a.age_steps == {0: 3, 1: 1, 2: 1, 3: 1}
    assert V2vCounts.from_json(a.to_json(5)) == a
    summary = a.summary(DT)
    assert summary["age_at_use_s"] == {"median": 0.05, "p99": pytest.approx(0.295), "samples": 6}
    assert V2vCounts().summary(DT)["age_at_use_s"] is None


# ---- 9. the engine ----------------------------------------------------------------------------


def engine_run(v2x: V2x | None, *, force_general: bool = False) -> Simulation:
    config = single_lane(
        road_length_m=1500.0,
        duration_s=120.0,
        demand=Demand(flow_vph=2400.0, cav_share=0.8),
        record_trajectories=True,
        v2x=v2x,
    )
    sim = Simulation(config)
    if force_general:
        sim._perfect_v2v = False  # the general path on a perfect channel
    sim.run()
    return sim


def test_the_general_v2v_path_on_a_perfect_channel_equals_the_fast_path() -> None:
    fast = engine_run(None)
    general = engine_run(V2x(channel=Channel(rate_hz=10.0, loss=0.0)), force_general=True)
    assert fast._perfect_v2v and not general._perfect_v2v
    a, b = fast.result().trajectories, general.result().trajectories
    # Joiners drive the cooperative law on the V2V data (at 2400 veh/h none completes a join).
    assert a.size > 10_000 and np.any(a["role"] == Role.JOINING)
    assert a.tobytes() == b.tobytes()
    for sim in (fast, general):
        v2v = sim.v2x_summary()["v2v"]
        assert v2v["sent"] == v2v["delivered"] > 0 and v2v["dropped"] == 0
        assert sim.degradations() == {} and sim.link_changes == []


def test_half_the_beacons_lost_degrades_and_recovers_without_collision() -> None:
    sim = engine_run(V2x(channel=Channel(loss=0.5)))
    result = sim.result()
    assert result.collisions == 0 and result.min_gap_m > 0.0
    degradations = sim.degradations()
    assert degradations.get("radar", 0) > 0 and degradations.get("cooperative", 0) > 0
    v2v = sim.v2x_summary()["v2v"]
    assert v2v["sent"] == v2v["delivered"] + v2v["dropped"]
    assert v2v["dropped"] / v2v["sent"] == pytest.approx(0.5, abs=0.05)
    # Per vehicle the ladder alternates: degrade, recover, degrade, ...
    by_vehicle: dict[int, list[tuple[LinkMode, LinkMode]]] = {}
    for change in sim.link_changes:
        by_vehicle.setdefault(change.vehicle_id, []).append((change.before, change.after))
    for changes in by_vehicle.values():
        for k, (before, after) in enumerate(changes):
            assert (before, after) == (
                (LinkMode.COOPERATIVE, LinkMode.RADAR)
                if k % 2 == 0
                else (LinkMode.RADAR, LinkMode.COOPERATIVE)
            )


# ---- 10. the safety property -------------------------------------------------------------------


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31),
    loss=st.floats(0.0, 0.95),
    burst=st.tuples(st.floats(0.0, 0.2), st.floats(0.05, 1.0)),
    rate_hz=st.floats(1.0, 10.0),
    latency=st.tuples(st.floats(0.0, 0.5), st.floats(0.0, 0.2)),
    noise=st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 0.5)),
    actuator=st.tuples(st.floats(0.0, 0.5), st.floats(0.0, 0.2)),
    incident=st.tuples(st.floats(15.0, 45.0), st.floats(3.0, 30.0), st.floats(200.0, 800.0)),
    duration_s=st.sampled_from([60.0, 75.0, 90.0]),
    cav_share=st.floats(0.3, 1.0),
)
def test_no_collision_under_any_channel_radar_and_drivetrain(
    seed: int,
    loss: float,
    burst: tuple[float, float],
    rate_hz: float,
    latency: tuple[float, float],
    noise: tuple[float, float],
    actuator: tuple[float, float],
    incident: tuple[float, float, float],
    duration_s: float,
    cav_share: float,
) -> None:
    v2x = V2x(
        channel=Channel(
            rate_hz=rate_hz,
            latency_s=latency[0],
            jitter_s=latency[1],
            loss=loss,
            burst_enter=burst[0],
            burst_exit=burst[1],
        ),
        radar=Radar(gap_noise_m=noise[0], speed_noise_mps=noise[1]),
    )
    config = single_lane(
        model=Model(vehicle=Vehicle(actuator_lag_s=actuator[0], actuator_delay_s=actuator[1])),
        road_length_m=1000.0,
        duration_s=duration_s,
        seed=seed,
        demand=Demand(flow_vph=2400.0, cav_share=cav_share),
        incidents=(Incident(incident[0], incident[1], 0.0, incident[2]),),
        v2x=v2x,
    )
    result = Simulation(config).run()
    assert result.collisions == 0
    assert result.min_gap_m > 0.0


# ---- 11. formation ----------------------------------------------------------------------------


def formation(n: int, role: list[Role], pid: list[int]) -> FormationState:
    return FormationState(
        role=np.array(role, np.int64),
        platoon_id=np.array(pid, np.int64),
        join_since_s=np.zeros(n),
        retry_at_s=np.zeros(n),
        next_platoon_id=max(pid) + 1,
    )


def one_lane(n: int, spacing: float, linked: list[bool], state: FormationState) -> None:
    model = Model()
    ahead = np.arange(-1, n - 1, dtype=np.int64)
    spacings = np.full(n, spacing)
    spacings[0] = FAR_SPACING_M
    speed = np.full(n, 25.0)
    update_formation(
        state,
        100.0,
        np.ones(n, bool),
        ahead,
        spacings,
        speed,
        speed.copy(),
        model,
        linked=np.array(linked),
    )


def desired_spacing_m(model: Model, speed: float = 25.0) -> float:
    return model.road.jam_spacing_m + model.controller.time_gap_s * speed


def test_a_member_with_a_degraded_link_splits_off_and_leads_the_rear() -> None:
    lead, follow = Role.LEADER, Role.FOLLOWER
    state = formation(4, [lead, follow, follow, follow], [1, 1, 1, 1])
    one_lane(4, desired_spacing_m(Model()), [True, False, True, True], state)
    assert state.role.tolist() == [lead, lead, follow, follow]
    assert state.platoon_id[0] == 1
    new = state.platoon_id[1]
    assert new not in (0, 1) and state.platoon_id[2:].tolist() == [new, new]
    # All linked: nothing changes.
    intact = formation(4, [lead, follow, follow, follow], [1, 1, 1, 1])
    one_lane(4, desired_spacing_m(Model()), [True] * 4, intact)
    assert intact.role.tolist() == [lead, follow, follow, follow]
    assert intact.platoon_id.tolist() == [1, 1, 1, 1]


def test_an_unlinked_cav_joins_no_one() -> None:
    lead, follow = Role.LEADER, Role.FOLLOWER
    spacing = desired_spacing_m(Model()) + 5.0  # within reach of a catch-up
    linked_cav = formation(4, [lead, follow, follow, Role.NONE], [1, 1, 1, 0])
    one_lane(4, spacing, [True] * 4, linked_cav)
    assert linked_cav.role[3] == Role.JOINING and linked_cav.platoon_id[3] == 1  # the control
    unlinked = formation(4, [lead, follow, follow, Role.NONE], [1, 1, 1, 0])
    one_lane(4, spacing, [True, True, True, False], unlinked)
    assert unlinked.role[3] == Role.LEADER  # alone: a platoon of its own
    assert unlinked.platoon_id[3] not in (0, 1)
    assert unlinked.role[:3].tolist() == [lead, follow, follow]
