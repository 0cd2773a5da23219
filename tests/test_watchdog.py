"""The platform's watchdog over each CAV in real time, and a real-time CAV's radio.

The watchdog's figures come from the kinematics by hand: a beacon dead-reckoned at constant
acceleration to the tick's end, a deadline missed, a state that jumps back (a SIGSTOPped node
resuming), a hand-back that continues the world's state, a take-over after a long silence; a
position never moves backwards. The radio's from the channel's terms: loss, rate, latency on
the wall clock.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from platoon.agents.radio import RealtimeRadio
from platoon.agents.watchdog import Verdict, Watchdog, discontinuity
from platoon.behaviour.guard import platform_accel_mps2, safe_speed_mps
from platoon.behaviour.planner import integrate
from platoon.comms.channel import Channel
from platoon.engine.booking import ReportedState
from platoon.model.dynamics import min_accel_mps2
from platoon.model.params import Model
from platoon.types import Beacon, Role

MODEL = Model()
DT = MODEL.step_s
VID = 7


def beacon(
    position_m: float,
    speed_mps: float,
    stamp_s: float,
    *,
    accel_mps2: float = 0.0,
    step: int | None = None,
    seq: int = 1,
    vehicle_id: int = VID,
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
        seq=seq,
        stamp_s=stamp_s,
        step=round(stamp_s / DT) if step is None else step,
    )


def state(position_m: float, speed_mps: float) -> ReportedState:
    return ReportedState(position_m, speed_mps, 0.0, int(Role.FOLLOWER), 3)


# ---- discontinuity ----------------------------------------------------------------------------


def test_a_state_continues_the_motion_within_one_step_and_the_slack() -> None:
    x, v = 500.0, 20.0  # one step covers v dt = 2 m, +- the 1 m slack (and a_max dt^2 / 2)
    for moved in (-0.9, 0.0, 2.0, 2.9):
        assert discontinuity(x, v, state(x + moved, v), MODEL) is None, moved
    for moved in (-50.0, -1.1, 3.5, 40.0):
        assert discontinuity(x, v, state(x + moved, v), MODEL) is not None, moved
    # Speed: within a_min dt and a_max dt of v, +- 2 m/s of slack (a_min = -5 m/s2).
    assert discontinuity(x, v, state(x + 2.0, 17.6), MODEL) is None
    assert discontinuity(x, v, state(x + 2.0, 17.0), MODEL) is not None
    assert discontinuity(x, v, state(x + 2.0, 25.0), MODEL) is not None


# ---- the watchdog -----------------------------------------------------------------------------


def test_a_beacon_every_step_is_followed_dead_reckoned_to_the_tick() -> None:
    dog = Watchdog(deadline_s=0.25, takeover_s=2.0)
    for k in range(20):
        t = k * DT
        b = beacon(100.0 + 20.0 * t, 20.0, t, accel_mps2=0.5)
        d = dog.decide(VID, t + 0.01, t + 0.01, b, b.position_m, 20.0, t + DT, MODEL)
        assert d.verdict is Verdict.REPORT, k
        assert d.state is not None
        # x + v T + a T^2 / 2 and v + a T over the T = dt to the tick's end.
        assert d.state.position_m == pytest.approx(b.position_m + 20.0 * DT + 0.25 * DT * DT)
        assert d.state.speed_mps == pytest.approx(20.0 + 0.5 * DT)
    assert dog.fallback_since_s == {}


def test_a_braking_beacon_is_dead_reckoned_to_its_stop_not_backwards() -> None:
    dog = Watchdog(deadline_s=0.5, takeover_s=2.0)
    b = beacon(300.0, 0.3, 10.0, accel_mps2=-3.0)  # stops after 0.1 s, 0.015 m on
    d = dog.decide(VID, 10.0, 10.0, b, 300.0, 0.3, 10.3, MODEL)
    assert d.verdict is Verdict.REPORT and d.state is not None
    assert d.state.position_m == pytest.approx(300.0 + 0.3**2 / 6.0)
    assert d.state.speed_mps == 0.0


def test_a_missed_deadline_falls_back_once_then_holds() -> None:
    dog = Watchdog(deadline_s=0.25, takeover_s=2.0)
    b = beacon(200.0, 20.0, 1.0)
    # Exactly at the deadline it is still followed (binary-exact times: 1.25 - 1.0 = 0.25).
    assert dog.decide(VID, 1.25, 1.0, b, 200.0, 20.0, 1.1, MODEL).verdict is Verdict.REPORT
    d = dog.decide(VID, 1.3, 1.0, b, 200.0, 20.0, 1.1, MODEL)
    assert d.verdict is Verdict.FALLBACK and d.state is None
    assert "no beacon for 0.30 s" in d.detail
    assert dog.fallback_since_s == {VID: 1.3}
    for now in (1.4, 1.8, 2.5, 3.2):  # the same silence: the platform keeps braking
        assert dog.decide(VID, now, 1.0, b, 200.0, 15.0, now, MODEL).verdict is Verdict.HOLD
    assert dog.fallback_since_s == {VID: 1.3}  # it began once


def test_no_beacon_at_all_falls_back() -> None:
    dog = Watchdog(deadline_s=0.25, takeover_s=2.0)
    d = dog.decide(VID, 3.0, None, None, 0.0, 20.0, 3.0, MODEL)
    assert d.verdict is Verdict.FALLBACK and "no beacon yet" in d.detail


def test_a_state_that_jumps_back_is_never_followed() -> None:
    """A SIGSTOPped node resumes with its old state, 50 m behind the world's: never REPORT."""
    dog = Watchdog(deadline_s=0.25, takeover_s=5.0)
    # Not yet in fallback: the jump itself fires the watchdog.
    jumped = beacon(450.0, 20.0, 2.0)
    d = dog.decide(VID, 2.0, 2.0, jumped, 500.0, 20.0, 2.1, MODEL)
    assert d.verdict is Verdict.FALLBACK and "does not continue" in d.detail
    # In fallback, its later beacons (fresh, after the fallback began) still jump: HOLD.
    for k in range(1, 10):
        now = 2.0 + k * DT
        world_x = 500.0 + 2.0 * k
        b = beacon(450.0 + 2.0 * k, 20.0, now, seq=1 + k)
        d = dog.decide(VID, now, now, b, world_x, 20.0, now + DT, MODEL)
        assert d.verdict is Verdict.HOLD and d.state is None, k


def test_a_beacon_that_continues_the_world_after_the_fallback_hands_back() -> None:
    dog = Watchdog(deadline_s=0.25, takeover_s=5.0)
    old = beacon(100.0, 20.0, 0.0)
    assert dog.decide(VID, 0.5, 0.0, old, 110.0, 20.0, 0.6, MODEL).verdict is Verdict.FALLBACK
    # The old beacon seen again (seen before the fallback began) is no hand-back.
    assert dog.decide(VID, 0.6, 0.0, old, 111.8, 18.0, 0.7, MODEL).verdict is Verdict.HOLD
    # The controller adopts the world's state (x = 113.4, v = 16, braking) and beacons it.
    adopted = beacon(113.4, 16.0, 0.7, accel_mps2=-4.0, seq=2)
    d = dog.decide(VID, 0.72, 0.71, adopted, 113.4, 16.0, 0.8, MODEL)
    assert d.verdict is Verdict.HANDBACK and d.state is not None
    assert d.state.position_m == pytest.approx(113.4 + 16.0 * DT - 2.0 * DT * DT)
    assert d.state.speed_mps == pytest.approx(16.0 - 4.0 * DT)
    assert dog.fallback_since_s == {}
    follow = beacon(115.0, 15.6, 0.8, accel_mps2=-4.0, seq=3)
    assert dog.decide(VID, 0.82, 0.81, follow, 115.0, 15.6, 0.9, MODEL).verdict is Verdict.REPORT


def test_only_a_beacon_received_after_the_fallback_began_hands_back() -> None:
    dog = Watchdog(deadline_s=0.25, takeover_s=5.0)
    b = beacon(100.0, 20.0, 1.0)  # received at 0.98
    # The world has it at 26 m/s: 20 m/s cannot continue that (>= 23.5 m/s within a step).
    d = dog.decide(VID, 1.0, 0.98, b, 100.0, 26.0, 1.1, MODEL)
    assert d.verdict is Verdict.FALLBACK and "speed" in d.detail
    # A tick later the world's state happens to match that old beacon (within the deadline):
    # still no hand-back, its controller has not answered since.
    assert dog.decide(VID, 1.1, 0.98, b, 102.0, 20.0, 1.2, MODEL).verdict is Verdict.HOLD


def test_silent_in_fallback_past_takeover_s_the_driver_takes_over() -> None:
    dog = Watchdog(deadline_s=0.25, takeover_s=2.0)
    b = beacon(100.0, 20.0, 0.0)
    assert dog.decide(VID, 1.0, 0.0, b, 120.0, 20.0, 1.0, MODEL).verdict is Verdict.FALLBACK
    assert dog.decide(VID, 2.9, 0.0, b, 140.0, 5.0, 2.9, MODEL).verdict is Verdict.HOLD
    d = dog.decide(VID, 3.1, 0.0, b, 141.0, 0.0, 3.1, MODEL)
    assert d.verdict is Verdict.TAKEOVER and "2.1 s" in d.detail
    assert dog.fallback_since_s == {}


def test_a_report_behind_the_world_is_held_at_the_world_position() -> None:
    dog = Watchdog(deadline_s=0.25, takeover_s=2.0)
    world_x = 302.0
    behind = beacon(299.5, 20.0, 1.0)  # dead-reckoned to 301.5: 0.5 m behind the world
    d = dog.decide(VID, 1.0, 1.0, behind, world_x, 20.0, 1.1, MODEL)
    assert d.verdict is Verdict.REPORT and d.state is not None
    assert d.state.position_m == world_x  # moved forward, never back
    assert d.state.speed_mps == 20.0
    ahead = beacon(300.5, 20.0, 1.0)  # dead-reckoned to 302.5: ahead, kept as reported
    d = dog.decide(VID, 1.0, 1.0, ahead, world_x, 20.0, 1.1, MODEL)
    assert d.state is not None and d.state.position_m == pytest.approx(302.5)


# ---- the real-time radio ----------------------------------------------------------------------


def radio(channel: Channel) -> RealtimeRadio:
    return RealtimeRadio(vehicle_id=2, channel=channel, seed=4, step_s=DT)


def test_with_total_loss_nothing_is_kept() -> None:
    r = radio(Channel(loss=1.0))
    for k in range(1, 30):
        assert not r.receive(beacon(100.0 + k, 20.0, k * DT, seq=k, vehicle_id=1), k * DT, 80.0)
    assert r.newest(1, 100.0) is None
    assert (r.counts.sent, r.counts.delivered, r.counts.dropped) == (29, 0, 29)


def test_a_kept_beacon_waits_for_its_latency_on_the_wall_clock() -> None:
    r = radio(Channel(latency_s=0.2))
    b = beacon(100.0, 20.0, 5.0, seq=4, vehicle_id=1)
    assert r.receive(b, 10.0, 80.0)
    assert r.newest(1, 10.1) is None
    assert r.newest(1, 10.25) == b
    assert r.newest(3, 10.25) is None  # another sender's queue is empty


def test_newest_is_the_highest_step_whose_latency_has_passed() -> None:
    r = radio(Channel(latency_s=0.2))
    for step, wall in ((5, 1.0), (9, 1.0), (7, 1.0), (12, 1.5)):
        assert r.receive(
            beacon(100.0 + step, 20.0, step * DT, step=step, seq=step, vehicle_id=1), wall, 80.0
        )
    newest = r.newest(1, 1.3)  # step 12 arrived at 1.5: still in its latency
    assert newest is not None and newest.step == 9
    newest = r.newest(1, 1.8)
    assert newest is not None and newest.step == 12


def test_the_radio_drops_what_was_not_on_the_air_or_out_of_range() -> None:
    r = radio(Channel(rate_hz=5.0, range_m=300.0))  # sender 1 sends odd steps ((k + 1) % 2 == 0)
    assert not r.receive(beacon(100.0, 20.0, 0.4, step=4, seq=4, vehicle_id=1), 1.0, 80.0)
    assert r.counts.sent == 0  # not transmitted: not counted as sent
    assert r.receive(beacon(100.0, 20.0, 0.5, step=5, seq=5, vehicle_id=1), 1.0, 80.0)
    assert not r.receive(beacon(500.0, 20.0, 0.7, step=7, seq=7, vehicle_id=1), 1.0, 80.0)
    assert (r.counts.sent, r.counts.delivered, r.counts.dropped) == (2, 1, 1)
    assert not r.receive(beacon(100.0, 20.0, 0.9, step=9, seq=0, vehicle_id=1), 1.0, 80.0)


def test_a_bad_spell_of_the_burst_chain_drops_everything() -> None:
    r = radio(Channel(burst_enter=1.0, burst_exit=0.0, loss=0.0, burst_loss=1.0))
    assert r.receive(beacon(100.0, 20.0, 0.1, step=1, seq=1, vehicle_id=1), 1.0, 80.0)  # good
    r.tick(2)  # enters the bad state (P = 1) and never leaves it
    for k in range(2, 8):
        r.tick(k + 1)
        assert not r.receive(beacon(100.0, 20.0, k * DT, step=k, seq=k, vehicle_id=1), 1.0, 80.0)


# ---- the platform: a real-time CAV's command through the guard ---------------------------------
B_MPS2 = -min_accel_mps2(MODEL.vehicle, MODEL.road)
S_J, LENGTH_M = MODEL.road.jam_spacing_m, MODEL.vehicle.length_m


@settings(max_examples=200, deadline=None)
@given(
    st.floats(0.0, 40.0),  # follower speed
    st.floats(0.0, 40.0),  # leader speed
    st.floats(0.0, 150.0),  # extra room over what full braking needs
    st.lists(st.tuples(st.floats(-50.0, 50.0), st.floats(-1.0, 1.0)), min_size=1, max_size=300),
)
def test_no_command_through_the_platform_makes_a_collision(
    v_f: float, v_l: float, extra_m: float, steps: list[tuple[float, float]]
) -> None:
    """Whatever a CAV's controller commands (a lie, a stale beacon, a flood's), step after
    step, while the vehicle ahead does anything within [-B, +3] m/s^2: from a state where full
    braking keeps the guard, the platform's acceleration keeps it and nobody touches."""
    need_m = v_f * DT + v_f * v_f / (2 * B_MPS2) - v_l * v_l / (2 * B_MPS2)
    x_f, x_l = 0.0, S_J + max(need_m, 0.0) + extra_m + 0.1
    for command, lead in steps:
        v_safe = float(safe_speed_mps(v_f, x_l - x_f, v_l, B_MPS2, S_J, DT))
        # the guard's invariant: full braking stops s_j behind where the vehicle ahead would
        # (below B dt the vehicle stops within the step, in v^2 / 2B, which the guard's
        # trapezoid v dt / 2 overstates, so there its test is the stop itself)
        room_m = x_l - x_f - S_J + v_l * v_l / (2 * B_MPS2)
        stops_m = v_f * v_f / (2 * B_MPS2)
        if v_f >= B_MPS2 * DT:
            assert v_safe >= v_f - B_MPS2 * DT - 1e-9
        else:
            assert stops_m <= room_m + 1e-9
        a_f = float(platform_accel_mps2(command, v_f, x_l - x_f, v_l, B_MPS2, S_J, DT))
        assert -B_MPS2 - 1e-12 <= a_f <= max(command, -B_MPS2) + 1e-12
        a_l = -B_MPS2 if lead < 0 else 3.0 * lead  # the leader brakes fully or does anything
        (xf,), (vf,), _ = integrate(np.array([x_f]), np.array([v_f]), np.array([a_f]), DT)
        (xl,), (vl,), _ = integrate(np.array([x_l]), np.array([v_l]), np.array([a_l]), DT)
        x_f, v_f, x_l, v_l = float(xf), float(vf), float(xl), float(vl)
        assert x_l - x_f - LENGTH_M >= S_J - LENGTH_M - 1e-9  # the jam gap, never less


def test_the_platform_passes_a_safe_command_and_brakes_an_unsafe_one() -> None:
    far = float(platform_accel_mps2(1.5, 20.0, 500.0, 20.0, B_MPS2, S_J, DT))
    near = float(platform_accel_mps2(1.5, 20.0, S_J + 20.0, 0.0, B_MPS2, S_J, DT))
    assert far == 1.5  # nothing to fear: the command as given
    assert near == -B_MPS2  # 20 m/s, 20 m from a stopped car: full braking, whatever it asked
