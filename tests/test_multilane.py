"""The multi-lane corridor engine: no collision ever, MOBIL by hand, ramps, platoons, books."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from platoon.behaviour.guard import can_brake_fully, gap_is_safe, safe_speed_mps
from platoon.behaviour.lanechange.base import (
    LaneChange,
    mobil_incentive_mps2,
    resolve_conflicts,
    wants_change,
)
from platoon.engine import (
    PAPER_CONFIGURATIONS,
    LanePolicy,
    PlatoonPolicy,
    Result,
    SimConfig,
    Simulation,
)
from platoon.road.corridor import Corridor, OdFlow, OffRamp, OnRamp
from platoon.scenario import ScenarioError, load, parse
from platoon.types import Role, VehicleClass

ROOT = Path(__file__).resolve().parent.parent
B, SJ, DT = 5.0, 1000.0 / 180.0, 0.1


def small_corridor(lanes: int = 3, links: int = 5) -> Corridor:
    return Corridor(
        link_lengths_m=(400.0,) * links,
        lanes=lanes,
        on_ramps=(OnRamp("on1", 1, 200.0),),
        off_ramps=(OffRamp("off2", 2),),
    )


def run(config: SimConfig) -> tuple[Simulation, Result]:
    sim = Simulation(config)
    return sim, sim.run()


# ---- safety, the invariant --------------------------------------------------------------------
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31),
    cav_share=st.floats(0.0, 1.0),
    lanes=st.integers(2, 6),
    through_vphpl=st.floats(300.0, 2200.0),
    ramp_vph=st.floats(0.0, 900.0),
    exit_share=st.floats(0.0, 0.4),
    config=st.sampled_from(sorted(PAPER_CONFIGURATIONS)),
)
def test_random_corridor_traffic_never_collides(
    seed: int,
    cav_share: float,
    lanes: int,
    through_vphpl: float,
    ramp_vph: float,
    exit_share: float,
    config: str,
) -> None:
    total = through_vphpl * lanes
    od = (
        OdFlow("start", "end", total * (1.0 - exit_share)),
        OdFlow("start", "off2", total * exit_share),
        OdFlow("on1", "end", ramp_vph * 0.7),
        OdFlow("on1", "off2", ramp_vph * 0.3),
    )
    config_ = SimConfig(
        corridor=small_corridor(lanes),
        od=od,
        cav_share=cav_share,
        duration_s=90.0,
        seed=seed,
        policy=PAPER_CONFIGURATIONS[config],
    )
    sim, result = run(config_)
    assert result.collisions == 0
    assert result.min_gap_m > 0.0
    assert result.arrived == result.trips.size + result.on_road_at_end + result.queued_at_end


# ---- MOBIL and the safety criterion by hand ---------------------------------------------------
def test_mobil_incentive_by_hand() -> None:
    # a_c' - a_c + p [(a_n' - a_n) + (a_o' - a_o)] = 1.0 + 0.5 (-0.3 + 0.4) = 1.05
    inc = mobil_incentive_mps2(0.0, 1.0, -0.2, -0.5, -0.3, 0.1, 0.5)
    assert inc == pytest.approx(1.05)
    params = LaneChange(threshold_mps2=0.2, bias_right_mps2=0.2)
    # left needs > th + bias = 0.4, right > th - bias = 0.0 (keep right)
    wants = wants_change([0.41, 0.39, 0.01, -0.01], [True, True, False, False], params)
    assert wants.tolist() == [True, False, True, False]


def test_safety_criterion_is_the_guards_invariant() -> None:
    # v^2 <= v_l^2 + 2 B (s - s_j): 30 m/s behind 20 m/s needs s >= s_j + (900 - 400) / 10.
    boundary = SJ + 50.0
    assert can_brake_fully(30.0, boundary + 0.01, 20.0, B, SJ, DT)
    assert not can_brake_fully(30.0, boundary - 0.01, 20.0, B, SJ, DT)
    # Equal speeds: any s > s_j will do for braking, but the minimum bumper gap (2 m) binds.
    length = 4.88
    ok = gap_is_safe(length + 2.01, 25.0, length, 0.0, 25.0, B, SJ, DT, 2.0)
    tight = gap_is_safe(length + 1.99, 25.0, length, 0.0, 25.0, B, SJ, DT, 2.0)
    assert ok and not tight
    # No leader: always safe.
    assert gap_is_safe(np.inf, 0.0, length, 0.0, 40.0, B, SJ, DT, 2.0)


def test_one_vehicle_per_gap_mandatory_first_then_incentive_then_id() -> None:
    gap = np.array([7, 7, 7, 3, 3])
    mandatory = np.array([False, True, False, False, False])
    incentive = np.array([2.0, 0.1, 2.0, 0.5, 0.5])
    ids = np.array([10, 11, 12, 14, 13])
    assert resolve_conflicts(gap, mandatory, incentive, ids).tolist() == [
        False,
        True,
        False,
        False,
        True,
    ]


# ---- ramps ------------------------------------------------------------------------------------
def test_on_ramp_vehicles_merge_before_the_ramp_ends() -> None:
    corridor = small_corridor(lanes=2)
    config = SimConfig(
        corridor=corridor,
        od=(OdFlow("start", "end", 2400.0), OdFlow("on1", "end", 700.0)),
        duration_s=200.0,
        demand_until_s=120.0,
        record_trajectories=True,
    )
    sim, result = run(config)
    traj = result.trajectories
    on_ramp = traj["lane"] < 0
    assert on_ramp.any()
    assert traj["position_m"][on_ramp].max() < corridor.ramp_end_m[0]
    assert result.collisions == 0
    ramp_trips = result.trips[result.trips["origin"] == 1]
    assert ramp_trips.size > 10
    assert result.queued_at_end == 0 and result.on_road_at_end == 0


def test_a_ramp_vehicle_waits_at_the_end_for_a_gap() -> None:
    corridor = Corridor((500.0,) * 3, lanes=1, on_ramps=(OnRamp("on1", 1, 100.0),))
    sim = Simulation(SimConfig(corridor=corridor, od=(), duration_s=60.0))
    # A dense, slow column in lane 0 alongside, and one ramp vehicle that cannot get in at first.
    x = 560.0 - 12.0 * np.arange(40)
    sim.add_vehicles(x, 3.0, VehicleClass.HUMAN, lane=0)
    sim.add_vehicles(560.0, 10.0, VehicleClass.HUMAN, lane=-1)
    lanes_seen, x_max = [], 0.0
    for _ in range(600):
        sim.step()
        v = sim.vehicles
        ramp = v["lane"] < 0
        lanes_seen.append(bool(ramp.any()))
        if ramp.any():
            x_max = max(x_max, float(v["position_m"][ramp].max()))
    assert lanes_seen[0] and not lanes_seen[-1]  # it waited, then merged
    assert x_max < corridor.ramp_end_m[0]
    assert sim.collisions == 0


def saturated_merge(yield_lookback: int, cav_share: float = 0.0) -> SimConfig:
    """Two lanes near capacity and a heavy on-ramp: the merge is oversaturated (CAVs, if any,
    platoon on both lanes, configuration A)."""
    return SimConfig(
        corridor=Corridor((400.0,) * 4, lanes=2, on_ramps=(OnRamp("on1", 1, 200.0),)),
        od=(OdFlow("start", "end", 3600.0), OdFlow("on1", "end", 1500.0)),
        duration_s=180.0,
        cav_share=cav_share,
        policy=PAPER_CONFIGURATIONS["A" if cav_share else "none"],
        lane_change=LaneChange(yield_lookback=yield_lookback),
        record_trajectories=True,
    )


def yields_kept_safe(cfg: SimConfig) -> tuple[Simulation, int, int]:
    """Run `cfg` checking at every step that every yield keeps the guard's invariant; the run,
    the yields and those by platoon members (followers, joiners)."""
    sim = Simulation(cfg)
    steps = round(cfg.duration_s / cfg.model.step_s)
    m = sim.model
    b, sj = -sim.planner.min_accel_mps2, m.road.jam_spacing_m
    yielded = by_members = 0
    for _ in range(steps):
        nb = sim.begin_step()
        s = sim._v
        # Every yielder keeps the guard's invariant behind the ramp vehicle it yields to and
        # behind its real leader (to rounding: the engine's own 1e-6 m/s slack aside).
        x, v = s["position_m"], s["speed_mps"]
        y = np.flatnonzero(nb.yields_to >= 0)
        yielded += y.size
        by_members += int(np.isin(s["role"][y], (Role.FOLLOWER, Role.JOINING)).sum())
        r, lead = nb.yields_to[y], nb.leader[y]
        assert np.all(s["lane"][y] == 0) and np.all(s["lane"][r] < 0)
        assert np.all(x[r] > x[y])
        assert np.all(can_brake_fully(v[y], x[r] - x[y], v[r], b, sj, DT))
        # Behind what it sees ahead (the virtual leader where that binds): full braking stops it
        # s_j behind (below B dt it stops within the step, in v^2 / 2B, which the guard's
        # trapezoid v dt / 2 overstates: there the test is the stop itself).
        vl = nb.ahead_speed_mps[y]
        room_m = nb.spacing_m[y] - sj + vl * vl / (2.0 * b)
        creeping = (v[y] < b * DT) & (v[y] * v[y] / (2.0 * b) <= room_m + 1e-9)
        ok = can_brake_fully(v[y], nb.spacing_m[y], vl, b, sj, DT) | creeping
        assert np.all(ok)
        real = lead >= 0
        v_safe = safe_speed_mps(v[y][real], (x[lead] - x[y])[real], v[lead][real], b, sj, DT)
        assert np.all(v_safe >= np.maximum(v[y][real] - b * DT, 0.0) - 1e-3)
        sim.form_platoons(nb)
        sim.finish_step(nb, sim.plan(nb))
    return sim, yielded, by_members


def test_at_a_saturated_merge_lane_0_yields_and_the_ramp_gets_in_safely() -> None:
    """Cooperative merging (Hidas 2005): lane-0 vehicles slow down for the ramp vehicles, so the
    ramp's own queue (the vertical one) stays short and the main lane queues instead; no yield
    ever breaks the guard's invariant."""
    sim, yielded, _ = yields_kept_safe(saturated_merge(3))
    result = sim.result()
    assert result.collisions == 0 and yielded > 0
    ramp_trips = result.trips[result.trips["origin"] == 1]
    assert ramp_trips.size > 20
    traj = result.trajectories
    assert traj["position_m"][traj["lane"] < 0].max() < sim.corridor.ramp_end_m[0]
    # Without yielding the ramp waits at its origin (fewer of its vehicles get through); with
    # it, lane 0 upstream of the merge slows down instead.
    _, without = run(saturated_merge(0))
    assert without.collisions == 0
    assert ramp_trips.size > 1.3 * np.count_nonzero(without.trips["origin"] == 1)
    assert result.queued_at_end <= without.queued_at_end
    upstream = (traj["lane"] == 0) & (traj["position_m"] > 300.0) & (traj["position_m"] < 600.0)
    w_traj = without.trajectories
    w_up = (w_traj["lane"] == 0) & (w_traj["position_m"] > 300.0) & (w_traj["position_m"] < 600.0)
    assert traj["speed_mps"][upstream].mean() < w_traj["speed_mps"][w_up].mean() - 2.0


def test_platoon_members_yield_at_a_merge_and_leave_their_platoon_for_it() -> None:
    """Issue 11 point 4: a follower or joiner in lane 0 yields like anyone else (its controller
    keeps its spacing behind the merging vehicle); once that vehicle is in, the member leads the
    rest of its platoon (formation's split at a car that cut in). Before, members never yielded."""
    sim, yielded, by_members = yields_kept_safe(saturated_merge(3, cav_share=0.8))
    result = sim.result()
    assert result.collisions == 0 and by_members > 0, (yielded, by_members)
    traj = result.trajectories
    # members of lane 0 whose vehicle ahead came off the ramp: the split left none of them a
    # follower behind it (trajectories are in (lane, position) order per step)
    ramp_ids = set(result.trips["vehicle_id"][result.trips["origin"] == 1].tolist())
    assert len(ramp_ids) > 20
    same_step = traj["time_s"][1:] == traj["time_s"][:-1]
    same_lane = (traj["lane"][1:] == 0) & (traj["lane"][:-1] == 0) & same_step
    behind_ramp = same_lane & np.isin(traj["vehicle_id"][1:], list(ramp_ids))
    assert behind_ramp.any()
    # the vehicle ahead of a follower is of its platoon, the ramp vehicle's too
    follower_behind = behind_ramp & (traj["role"][:-1] == Role.FOLLOWER)
    assert np.all(
        traj["platoon_id"][:-1][follower_behind] == traj["platoon_id"][1:][follower_behind]
    )


def test_moderate_demand_every_exit_is_taken() -> None:
    corridor = Corridor((500.0,) * 6, lanes=4, off_ramps=(OffRamp("off2", 2), OffRamp("off4", 4)))
    for name in ("none", "E"):
        config = SimConfig(
            corridor=corridor,
            od=(
                OdFlow("start", "end", 2400.0),
                OdFlow("start", "off2", 500.0),
                OdFlow("start", "off4", 500.0),
            ),
            duration_s=260.0,
            demand_until_s=150.0,
            policy=PAPER_CONFIGURATIONS[name],
        )
        _, result = run(config)
        assert result.missed_exits == 0
        exits = result.trips[result.trips["destination"] < 2]
        assert exits.size > 30
        # They left at their diverge: 1500 m or 2500 m from the start, within a step's travel.
        where = corridor.destination_position_m[exits["destination"]]
        assert np.all(np.abs(exits["distance_m"] - where) < 4.0)


# ---- platoons and lane policy -----------------------------------------------------------------
def platoon_runs(
    policy: PlatoonPolicy, max_size: int | None = None, lane_change: LaneChange | None = None
) -> Result:
    corridor = Corridor((400.0,) * 5, lanes=3)
    config = SimConfig(
        corridor=corridor,
        od=(OdFlow("start", "end", 4200.0),),
        cav_share=0.8,
        duration_s=180.0,
        policy=policy,
        record_trajectories=True,
        seed=3,
        book_both_fuels=True,
        lane_change=lane_change or LaneChange(),
    )
    return run(config)[1]


@pytest.mark.parametrize("per_link", [True, False])
def test_platoons_respect_max_size_and_per_link_never_spans_a_link_end(per_link: bool) -> None:
    result = platoon_runs(PlatoonPolicy(LanePolicy.ALL, 6, per_link))
    traj = result.trajectories
    member = traj["platoon_id"] > 0
    _, sizes = np.unique(
        np.stack((traj["time_s"][member], traj["platoon_id"][member])), axis=1, return_counts=True
    )
    assert sizes.max() <= 6
    assert sizes.max() >= 4  # platoons did form
    # Consecutive vehicles of one lane (trajectories are in (lane, position) order per step).
    same_step_lane = (traj["time_s"][1:] == traj["time_s"][:-1]) & (
        traj["lane"][1:] == traj["lane"][:-1]
    )
    pid = traj["platoon_id"]
    same_platoon = same_step_lane & member[1:] & (pid[1:] == pid[:-1])
    link = Corridor((400.0,) * 5).link_of(traj["position_m"])
    spans = same_platoon & (link[1:] != link[:-1])
    assert (not spans.any()) if per_link else spans.any()


def _on_lanes(traj: np.ndarray, cls: VehicleClass, lanes: tuple[int, ...]) -> float:
    """The share of this class's vehicle-steps past the entry that are on `lanes`."""
    mine = (traj["vehicle_class"] == cls) & (traj["position_m"] > 800.0)
    return float(np.isin(traj["lane"][mine], lanes).mean())


@pytest.mark.parametrize("lanes", [LanePolicy.LEFTMOST_1, LanePolicy.LEFTMOST_2])
def test_cavs_platoon_only_on_the_policy_lanes_and_choose_lanes_as_the_policy_says(
    lanes: LanePolicy,
) -> None:
    policy = PlatoonPolicy(lanes, 22, True)
    allowed = policy.platooning_lanes(3)
    share = {}
    for cav_lanes, bias in (("free", 0.0), ("free", 3.0), ("dedicated", 0.0)):
        lc = LaneChange(cav_lanes=cav_lanes, platooning_lane_bias_mps2=bias)
        traj = platoon_runs(policy, lane_change=lc).trajectories
        in_role = traj["role"] != Role.NONE
        assert in_role.any()
        assert np.isin(traj["lane"][in_role], allowed).all()  # platoons only on those lanes
        share[cav_lanes, bias] = (
            _on_lanes(traj, VehicleClass.CAV, allowed),
            _on_lanes(traj, VehicleClass.HUMAN, allowed),
        )
    # The paper's reading: CAVs enter and change lanes as humans do, so many CAV-steps are off
    # the platooning lanes (members keep their lane, so more than the human share stays); a
    # bias draws more of them there; dedicated lanes hold nearly all of them there.
    cav, dedicated = share["free", 0.0][0], share["dedicated", 0.0][0]
    assert dedicated > 0.95 and cav < dedicated - 0.25, share
    assert share["free", 3.0][0] > cav + 0.05, share


def test_one_run_books_the_fuel_with_and_without_drag_reduction() -> None:
    policy = PlatoonPolicy(LanePolicy.ALL, 6, True)
    off = platoon_runs(policy)
    corridor = Corridor((400.0,) * 5, lanes=3)
    base = SimConfig(
        corridor=corridor, od=(OdFlow("start", "end", 4200.0),), cav_share=0.8,
        duration_s=180.0, policy=policy, record_trajectories=True, seed=3,
        book_both_fuels=True,
    )  # fmt: skip
    model = base.model
    on_model = replace(model, fuel=replace(model.fuel, drag_reduction=True))
    on = run(replace(base, model=on_model))[1]
    # The switch changes the fuel booked, never the motion.
    assert on.trajectories.tobytes() != off.trajectories.tobytes()  # fuel_rate_lps differs
    assert np.array_equal(on.trajectories["position_m"], off.trajectories["position_m"])
    assert np.array_equal(on.trips["fuel_l"], off.trips["fuel_drag_on_l"])
    assert np.array_equal(on.trips["fuel_drag_on_l"], on.trips["fuel_l"])
    # Followers in platoons save fuel; nobody burns more for it.
    saved = off.trips["fuel_l"] - off.trips["fuel_drag_on_l"]
    assert saved.min() >= 0.0 and saved.max() > 0.0
    # not asked for, the drag-on fuel is not booked (and says so), the rest is the same
    plain = run(replace(base, book_both_fuels=False))[1]
    assert np.isnan(plain.trips["fuel_drag_on_l"]).all()
    assert np.array_equal(plain.trips["fuel_l"], off.trips["fuel_l"])


def test_a_run_ends_once_the_demand_is_over_and_everyone_has_left() -> None:
    config = SimConfig(
        corridor=small_corridor(),
        od=(OdFlow("start", "end", 1800.0),),
        demand_until_s=30.0,
        duration_s=3600.0,
    )
    sim, result = run(config)
    assert result.arrived == result.trips.size > 0
    assert result.on_road_at_end == result.queued_at_end == 0
    last_exit_s = float(result.trips["exit_time_s"].max())
    assert result.steps == round(last_exit_s / config.model.step_s)
    assert sim.finished


# ---- determinism and books --------------------------------------------------------------------
def test_same_seed_same_run_and_other_seed_other_run() -> None:
    config = SimConfig(
        corridor=small_corridor(),
        od=(OdFlow("start", "end", 3000.0), OdFlow("on1", "off2", 400.0)),
        duration_s=80.0,
        record_trajectories=True,
    )
    a, b = run(config)[1], run(config)[1]
    assert a.trajectories.size > 1000
    assert a.trajectories.tobytes() == b.trajectories.tobytes()
    assert a.trips.tobytes() == b.trips.tobytes()
    c = run(SimConfig(**{**config.__dict__, "seed": 2}))[1]
    assert c.trajectories.tobytes() != a.trajectories.tobytes()


def test_every_arrival_is_accounted_for_and_delay_is_eq_18() -> None:
    config = SimConfig(
        corridor=small_corridor(),
        od=(
            OdFlow("start", "end", 4500.0),
            OdFlow("start", "off2", 600.0),
            OdFlow("on1", "end", 600.0),
        ),
        duration_s=180.0,
    )
    sim, result = run(config)
    assert result.arrived == result.trips.size + result.on_road_at_end + result.queued_at_end
    assert result.trips.size > 50 and result.on_road_at_end > 0
    ids = np.concatenate((result.trips["vehicle_id"], sim.vehicles["vehicle_id"]))
    assert np.unique(ids).size == ids.size
    trips = result.trips
    # eq 18: delay = travel time - distance / v_f (to a step's rounding, and joiners' 7 %).
    free_flow_s = trips["distance_m"] / config.model.road.free_speed_mps
    assert np.allclose(trips["travel_time_s"] - trips["delay_s"], free_flow_s, atol=0.5)
    assert np.all(trips["fuel_l"] > 0.0)


# ---- scenario files ---------------------------------------------------------------------------
def test_the_example_scenario_loads_and_runs_clean() -> None:
    config = load(ROOT / "scenarios" / "corridor_small.yaml")
    assert config.policy == PAPER_CONFIGURATIONS["E"]
    assert config.corridor.lanes == 3 and config.corridor.length_m == 3000.0
    assert [r.name for r in config.corridor.on_ramps] == ["on1"]
    short = SimConfig(**{**config.__dict__, "duration_s": 60.0})
    assert run(short)[1].collisions == 0


@pytest.mark.parametrize(
    ("patch", "field"),
    [
        ({"corridor": {"lanes": 7}}, "corridor.lanes"),
        ({"corridor": {"on_ramps": [{"name": "a", "link": 9}]}}, "corridor.on_ramps[0].link"),
        ({"demand": {"od": [{"from": "start", "to": "no", "flow_vph": 1}]}}, "demand.od[0].to"),
        ({"demand": {"od": []}}, "demand.od"),
        ({"platooning": {"configuration": "F"}}, "platooning.configuration"),
        ({"platooning": {"configuration": "E", "max_size": 5}}, "platooning.configuration"),
        ({"platooning": {"max_size": 0}}, "platooning.max_size"),
        ({"lane_change": {"politeness": -1}}, "lane_change.politeness"),
        ({"lane_change": {"colour": 1}}, "lane_change.colour"),
        ({"road": {"length_m": 100}}, "road.length_m"),
        ({"road": {"capacity_speed_kmh": 120}}, "road.capacity_speed_kmh"),
    ],
)
def test_bad_corridor_scenarios_name_the_field(patch: dict[str, object], field: str) -> None:
    raw: dict[str, object] = {
        "corridor": {"lanes": 3, "off_ramps": [{"name": "x", "link": 1}]},
        "demand": {"od": [{"from": "start", "to": "x", "flow_vph": 100}]},
    }
    for key, value in patch.items():
        base = raw.get(key)
        merge = isinstance(base, dict) and isinstance(value, dict)
        raw[key] = {**base, **value} if merge else value  # type: ignore[dict-item]
    with pytest.raises(ScenarioError) as err:
        parse(raw)
    assert err.value.field == field
    assert "\n" not in str(err.value)


def test_max_size_unlimited_and_explicit_policy() -> None:
    raw = {
        "demand": {"od": [{"from": "start", "to": "end", "flow_vph": 100}]},
        "platooning": {"lanes": "leftmost_1", "max_size": "unlimited", "per_link": False},
    }
    config = parse(raw)
    assert config.policy == PlatoonPolicy(LanePolicy.LEFTMOST_1, None, False)
