"""The attack injector (issue 10 point 7): the F2MD attack classes as pure functions of the
target's true state (fast), the node's arguments, one attacker node in-process against a fake
world, and one short lockstep attack through `platoon run --attack` (slow)."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from platoon.attacks import (
    Attack,
    AttackClass,
    Parameters,
    ReplayLine,
    Scene,
    advance,
    others_of,
    parse_class,
    predicted_truth,
    sybil_identities,
)
from platoon.types import Beacon, LinkMode, Role, WorldSnapshot

ROOT = Path(__file__).resolve().parent.parent
ROAD_M = 3000.0
DT = 0.1


def truth(step: int, x: float = 500.0, v: float = 20.0, vid: int = 4) -> Beacon:
    """The target's true state at `step`."""
    return Beacon(vid, 0, x + v * DT * step, v, 0.0, 4.88, 1, 1, Role.FOLLOWER, step, step * DT,
                  step)  # fmt: skip


def forged(kind: AttackClass, steps: int = 50, seed: int = 1, **scene: object) -> list[Beacon]:
    """One forged beacon per step (per-step classes that always send one)."""
    attack = Attack(kind, Parameters(road_length_m=ROAD_M), seed)
    out = []
    for k in range(1, steps + 1):
        attack.observe(truth(k))
        got = attack.forge(Scene(truth(k), **scene))  # type: ignore[arg-type]
        assert len(got) == 1, (kind, got)
        out.append(got[0])
    return out


# ---- the classes --------------------------------------------------------------------------------
def test_classes_have_f2md_ids_and_names() -> None:
    assert [c.value for c in AttackClass] == [*range(1, 17), 18, 19]
    assert AttackClass(2).title == "ConstPosOffset" and AttackClass(16).title == "GridSybil"
    assert parse_class("2") is parse_class("constposoffset") is parse_class("CONST_POS_OFFSET")
    assert parse_class("DoS") is AttackClass.DOS and parse_class(" 12 ").title == "DelayedMessages"
    for bad in ("0", "17", "20", "ConstPosition", "", "1" * 50):
        with pytest.raises(ValueError, match="attack class id or name"):
            parse_class(bad)
    assert {c for c in AttackClass if c.flood} == {AttackClass(i) for i in (13, 14, 15, 18, 19)}
    assert {c for c in AttackClass if c.sybil} == {AttackClass(i) for i in (16, 18, 19)}


def test_parameters_are_f2mds_and_checked() -> None:
    p = Parameters()
    assert (p.road_length_m, p.pos_offset_m, p.max_speed_mps, p.speed_offset_mps) == (
        3900.0, 70.0, 40.0, 7.0,
    )  # fmt: skip
    assert (p.stop_probability, p.delay_beacons, p.sybils, p.sybil_gap_m) == (0.01, 5, 5, 5.0)
    for bad in ({"pos_offset_m": -1.0}, {"road_length_m": float("nan")},
                {"stop_probability": 1.5}, {"sybils": 0}):  # fmt: skip
        with pytest.raises(ValueError):
            Parameters(**bad)  # type: ignore[arg-type]


def test_const_pos_stays_put_on_the_road() -> None:
    out = forged(AttackClass.CONST_POS)
    assert len({b.position_m for b in out}) == 1 and 0.0 <= out[0].position_m <= ROAD_M
    assert all(b.speed_mps == 20.0 and b.step == k for k, b in enumerate(out, 1))


def test_const_pos_offset_is_one_draw_of_56_to_84_m_ahead() -> None:
    offsets = {round(b.position_m - truth(b.step).position_m, 9) for b in forged(AttackClass(2))}
    assert len(offsets) == 1 and 56.0 <= offsets.pop() <= 84.0


def test_random_pos_is_anywhere_on_the_road_and_its_offset_within_35_m() -> None:
    spots = [b.position_m for b in forged(AttackClass.RANDOM_POS, 200)]
    assert len(set(spots)) == 200 and min(spots) >= 0.0 and max(spots) <= ROAD_M
    assert max(spots) - min(spots) > ROAD_M / 2
    off = [b.position_m - truth(b.step).position_m for b in forged(AttackClass(4), 200)]
    assert max(np.abs(off)) <= 35.0 and min(off) < -20.0 and max(off) > 20.0


def test_speed_lies() -> None:
    const = {b.speed_mps for b in forged(AttackClass.CONST_SPEED)}
    assert len(const) == 1 and 0.0 <= const.pop() <= 40.0
    offset = {round(b.speed_mps - 20.0, 9) for b in forged(AttackClass.CONST_SPEED_OFFSET)}
    assert len(offset) == 1 and 5.6 <= offset.pop() <= 8.4
    rand = [b.speed_mps for b in forged(AttackClass.RANDOM_SPEED, 200)]
    assert min(rand) >= 0.0 and max(rand) <= 40.0 and len(set(rand)) == 200
    deltas = np.array([b.speed_mps - 20.0 for b in forged(AttackClass(8), 200)])
    assert np.all((np.abs(deltas) >= 5.6) & (np.abs(deltas) <= 8.4))
    assert (deltas > 0).any() and (deltas < 0).any()
    # Positions are the truth's; a speed lie is never a negative speed (along the lane).
    slow = Attack(AttackClass.RANDOM_SPEED_OFFSET, seed=3)
    lies = [slow.forge(Scene(replace(truth(k), speed_mps=1.0)))[0] for k in range(100)]
    assert min(b.speed_mps for b in lies) == 0.0
    assert all(b.position_m == truth(b.step).position_m for b in forged(AttackClass(7)))


def test_eventual_stop_freezes_where_it_began() -> None:
    always = Attack(AttackClass.EVENTUAL_STOP, Parameters(stop_probability=1.0))
    out = [always.forge(Scene(truth(k)))[0] for k in range(1, 20)]
    assert {b.position_m for b in out} == {truth(1).position_m}
    assert all(b.speed_mps == 0.0 and b.accel_mps2 == 0.0 for b in out)
    assert [b.step for b in out] == list(range(1, 20))  # stamped as the current step
    never = Attack(AttackClass.EVENTUAL_STOP, Parameters(stop_probability=0.0))
    assert all(never.forge(Scene(truth(k))) == [] for k in range(500))
    f2md = Attack(AttackClass.EVENTUAL_STOP, seed=7)  # 0.01 per beacon: after ~100 beacons
    began = next(k for k in range(1, 2000) if f2md.forge(Scene(truth(k))))
    assert f2md.stopped_at is not None and f2md.stopped_at.step == began


def test_disruptive_takes_a_random_neighbours_state_in_the_targets_name() -> None:
    others = [truth(0, x=100.0 * i, v=float(i), vid=10 + i) for i in range(1, 6)]
    out = forged(AttackClass.DISRUPTIVE, 100, others=others)
    assert {b.vehicle_id for b in out} == {4}
    assert {b.position_m for b in out} == {o.position_m for o in others}
    alone = Attack(AttackClass.DISRUPTIVE)
    assert alone.forge(Scene(truth(1))) == []


def test_delayed_messages_send_the_state_of_five_beacons_ago_as_now() -> None:
    attack = Attack(AttackClass.DELAYED_MESSAGES)
    sent = []
    for k in range(1, 12):
        attack.observe(truth(k))
        sent.append(attack.forge(Scene(truth(k))))
    assert sent[:5] == [[]] * 5  # the line is not full yet
    for k, got in enumerate(sent[5:], start=6):
        assert got[0].position_m == truth(k - 5).position_m
        assert (got[0].step, got[0].seq, got[0].stamp_s) == (k, k, k * DT)


def test_dos_classes_send_one_message_per_call() -> None:
    assert forged(AttackClass.DOS, 5) == [truth(k) for k in range(1, 6)]
    rand = forged(AttackClass.DOS_RANDOM, 100)
    assert all(0.0 <= b.position_m <= ROAD_M and 0.0 <= b.speed_mps <= 40.0 for b in rand)
    others = [truth(0, x=1000.0, vid=9)]
    assert {b.position_m for b in forged(AttackClass.DOS_DISRUPTIVE, 5, others=others)} == {
        others[0].position_m
    }
    who = [b.vehicle_id for b in forged(AttackClass.DOS_RANDOM_SYBIL, 8, sybil_ids=(5, 6, 7))]
    assert who == [4, 5, 6, 7, 4, 5, 6, 7]  # the target and its Sybils in turn
    who = [b.vehicle_id for b in forged(AttackClass(19), 3, others=others, sybil_ids=(5,))]
    assert who == [4, 5, 4]


def test_grid_sybil_puts_ghosts_in_a_column_behind_the_target() -> None:
    attack = Attack(AttackClass.GRID_SYBIL, Parameters(sybils=3))
    ghosts = attack.forge(Scene(truth(10), sybil_ids=(5, 6, 7, 8)))
    assert [g.vehicle_id for g in ghosts] == [5, 6, 7]  # at most `sybils`
    pitch = truth(10).length_m + 5.0
    for i, g in enumerate(ghosts, start=1):
        assert abs(g.position_m - (truth(10).position_m - i * pitch)) <= 0.5
        assert g.speed_mps == 20.0 and g.step == 10


def test_the_same_seed_tells_the_same_lies() -> None:
    for kind in (AttackClass.RANDOM_POS, AttackClass.RANDOM_SPEED_OFFSET, AttackClass.CONST_POS):
        assert forged(kind, 20, seed=5) == forged(kind, 20, seed=5)
        assert forged(kind, 20, seed=5) != forged(kind, 20, seed=6)


def test_replay_line_gives_what_was_captured_lag_steps_before() -> None:
    line: ReplayLine[str] = ReplayLine(10, keep=16)
    for k in range(100):
        line.add(k, f"msg {k}")
    line.add(99, "a second one of step 99")  # the first of a step is kept
    assert line.due(109) == "msg 99" and line.due(95) == "msg 85" and line.due(9) is None
    with pytest.raises(ValueError):
        ReplayLine(0)


# ---- the truth from /world/state ----------------------------------------------------------------
def snapshot(step: int = 100) -> WorldSnapshot:
    ids = np.array([1, 3, 4, 5, 6], np.int64)
    return WorldSnapshot(
        step=step,
        stamp_s=step * DT,
        vehicle_id=ids,
        vehicle_class=np.array([0, 1, 1, 1, 1], np.int64),
        lane=np.array([0, 0, 0, 0, 1], np.int64),
        position_m=np.array([400.0, 300.0, 250.0, 230.0, 240.0]),
        speed_mps=np.array([20.0, 20.0, 2.0, 20.0, 20.0]),
        accel_mps2=np.array([0.0, 1.0, -5.0, 0.0, 0.0]),
        length_m=np.full(5, 4.88),
        platoon_id=np.array([0, 3, 3, 3, 0], np.int64),
        role=np.array([0, 1, 2, 2, 0], np.int64),
        fuel_rate_lps=np.zeros(5),
        link_mode=np.zeros(5, np.int64),
    )


def test_advance_integrates_as_the_engine() -> None:
    from platoon.behaviour.planner import integrate

    for x, v, a in ((0.0, 20.0, 1.0), (10.0, 2.0, -5.0), (5.0, 0.0, -1.0), (0.0, 3.0, 0.0)):
        ex, ev, _ = integrate(np.array([x]), np.array([v]), np.array([a]), DT)
        assert advance(x, v, a, DT) == pytest.approx((ex[0], ev[0]))


def test_predicted_truth_is_the_next_step_with_the_genuine_fields_carried_on() -> None:
    snap = snapshot(100)
    assert predicted_truth(snap, 99, DT) is None
    got = predicted_truth(snap, 4, DT)
    assert got is not None and (got.step, got.stamp_s, got.seq) == (101, pytest.approx(10.1), 101)
    assert got.speed_mps == pytest.approx(1.5) and got.role is Role.FOLLOWER
    genuine = replace(truth(95), seq=40, platoon_index=2, link_mode=LinkMode.RADAR)
    got = predicted_truth(snap, 4, DT, genuine)
    assert got is not None and (got.seq, got.platoon_index, got.link_mode) == (
        46, 2, LinkMode.RADAR,
    )  # fmt: skip
    assert [b.vehicle_id for b in others_of(snap, 4, DT)] == [1, 3, 5, 6]


def test_sybils_are_the_vehicles_behind_in_the_lane_then_spare_ids() -> None:
    snap = snapshot()
    assert sybil_identities(snap, 3, 5, 1000) == [4, 5, 1000, 1001, 1002]
    assert sybil_identities(snap, 4, 1, 1000) == [5]
    assert sybil_identities(snap, 99, 2, 99) == [100, 101]


# ---- the suite's measures -----------------------------------------------------------------------
def test_the_suite_measures_refusals_detections_and_costs() -> None:
    from studies.security import _refusals, cases, measures, target_of

    assert target_of("scenarios/hil.yaml") == 4  # CAVs 3..7: a CAV ahead and one behind
    keys = [c.key for c in cases(["lockstep"], [AttackClass(2)], ["insider", "outsider"])]
    assert keys == ["lockstep-honest", "lockstep-02-ConstPosOffset-insider",
                    "lockstep-02-ConstPosOffset-outsider"]  # fmt: skip
    assert _refusals("messages refused: implausible 13, unsigned 2") == {
        "implausible": 13, "unsigned": 2,
    }  # fmt: skip
    fleet = {"vehicles": 2, "vehicle_s": 100.0, "distance_m": 2000.0, "fuel_l": 0.2}
    honest = {"rejected": {"stale": 3}, "fleet": fleet, "misbehaviour": []}
    books = {"total": 100, "deliveries": 200, "first_s": 10.0, "target": 4,
             "sent_per_s": {str(s): 10 for s in range(10, 20)}}  # fmt: skip
    result = {
        "attack": books,
        "rejected": {"stale": 5, "implausible": 98},
        "misbehaviour": [{"t_s": 5.0, "suspect": 4}, {"t_s": 15.0, "suspect": 4},
                         {"t_s": 12.0, "suspect": 9}],  # before the attack; someone else
        "refused_at": [[9.0, {"stale": 1}], [11.5, {"stale": 1}], [12.5, {"implausible": 50}]],
        "fleet": {**fleet, "vehicle_s": 110.0, "fuel_l": 0.3},
    }  # fmt: skip
    m = measures(result, honest)
    assert m["reasons"] == {"implausible": 98, "stale": 2} and m["refused"] == 100
    assert m["refused_share"] == 0.5 and m["after_share"] == 0.5 and m["detection_rate"] == 0.5
    assert m["time_to_detect_s"] == pytest.approx(1.5)  # the stale event at 11.5: an attack reason
    assert m["time_to_detect_bound"]  # from a refusal event, not a detection
    assert m["time_change"] == pytest.approx(0.1) and m["fuel_change"] == pytest.approx(0.5)


# ---- the node -----------------------------------------------------------------------------------
ATTACK_USAGE = [
    (["attack", "--target", "4"], "the following arguments are required: --class"),
    (["attack", "--class", "99", "--target", "4"], "argument --class: must be an attack class"),
    (["attack", "--class", "2", "--target", "0"], "argument --target: must be a vehicle id"),
    (["attack", "--class", "2", "--target", "4", "--rate-hz", "100"], "only for the DoS"),
    (["attack", "--class", "13", "--target", "4", "--sybils", "3"], "only for the Sybil"),
    (["attack", "--class", "2", "--target", "4", "--insider", "--outsider"], "not allowed"),
    (["attack", "--class", "2", "--target", "4", "--insider", "--unsigned"], "only for an"),
    (["attack", "--class", "2", "--target", "4", "--param", "x=1"], "NAME must be one of"),
    (["attack", "--class", "2", "--target", "4", "--param", "sybils=0"], "--param: sybils"),
    (["attack", "--class", "2", "--target", "4", "--insider", "--keys", "/no/such"], "/no/such"),
]


@pytest.mark.ros
@pytest.mark.parametrize(
    ("argv", "needle"), ATTACK_USAGE, ids=[" ".join(a) for a, _ in ATTACK_USAGE]
)
def test_attack_arguments_are_one_line(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("rclpy")
    from tools.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("platoon: error: ") and err.count("\n") == 1, err
    assert needle in err, err


@pytest.mark.ros
def test_an_insider_forges_the_next_step_signed_with_the_targets_key(tmp_path: Path) -> None:
    """In-process, a private domain: a fake /world/state of step k; the attacker's beacon for
    step k + 1 verifies as vehicle 4's (insider) and is refused as another authority's
    (outsider)."""
    from ros_helpers import new_domain_id, require_ros, ros_env

    require_ros()
    import rclpy
    from platoon_msgs.msg import V2VBeacon  # type: ignore[attr-defined]
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from nodes.attacker import AttackerNode, Signer
    from nodes.common import Mode
    from platoon.security import MessageKind, create_authority, vehicle_principal
    from platoon_msgs_py.channels import BEACONS, WORLD_STATE
    from platoon_msgs_py.trust import Trust

    keys = create_authority(tmp_path / "keys", [vehicle_principal(4), vehicle_principal(5)])
    checker = Trust.load(keys, vehicle_principal(5))
    verdicts: dict[bool, list[object]] = {}
    with ros_env(new_domain_id()):
        for insider in (True, False):
            context = Context()
            rclpy.init(context=context)
            executor = SingleThreadedExecutor(context=context)
            signer = Signer(insider, str(keys), 4, unsigned=False)
            attack = Attack(AttackClass.CONST_POS_OFFSET, Parameters(road_length_m=ROAD_M))
            node = AttackerNode(attack, 4, Mode.LOCKSTEP, signer, start_s=0.0, step_s=DT,
                                context=context)  # fmt: skip
            world = rclpy.create_node("fake_world", context=context)
            state = world.create_publisher(
                type(WORLD_STATE.to_msg(snapshot())), WORLD_STATE.topic, WORLD_STATE.profile()
            )
            got: list[V2VBeacon] = []
            world.create_subscription(V2VBeacon, BEACONS.topic_for(4), got.append,
                                      BEACONS.profile(True))  # fmt: skip
            for n in (node, world):
                executor.add_node(n)
            deadline = time.monotonic() + 20.0
            step = 100
            while not got and time.monotonic() < deadline:
                state.publish(WORLD_STATE.to_msg(snapshot(step)))
                step += 1
                executor.spin_once(timeout_sec=0.2)
            assert got, "no forged beacon"
            beacon = BEACONS.from_msg(got[0])
            assert beacon.vehicle_id == 4 and beacon.step == beacon.seq
            assert 56.0 <= beacon.position_m - 250.0 <= 84.0 + 1.0  # the offset, ahead
            verdicts[insider] = [
                checker.check(got[0], MessageKind.BEACON, vehicle_principal(4), beacon.stamp_s)
            ]
            assert node.sent["forged"] >= 1 and node.books(insider, 1)["total"] >= 1
            executor.shutdown()
            node.destroy_node()
            world.destroy_node()
            signer.close()
            rclpy.shutdown(context=context)
    assert verdicts[True] == [None]  # a valid signature: only plausibility can stop it
    assert verdicts[False] == ["bad_certificate"]  # its own authority's certificate


# ---- end to end ---------------------------------------------------------------------------------
@pytest.mark.slow
def test_a_short_lockstep_attack_through_the_launcher(tmp_path: Path) -> None:
    """`platoon run hil.yaml --attack "--class 2 --target 4 --insider"` for 20 s: the attacker
    runs on the run's domain with its keys, prints its books, and its lies are refused."""
    from runtime_helpers import platoon, run_dir_of

    helps = platoon(["run", "--help"], timeout_s=60, check=False).stdout
    if "--attack" not in helps:
        pytest.skip("`platoon run` does not accept --attack yet (tools/run.py)")
    args = "--class 2 --target 4 --insider --start-s 5 --scenario scenarios/hil.yaml"
    run_args = ["run", "scenarios/hil.yaml", "--duration-s", "20", "--no-render"]
    proc = platoon(
        [*run_args, "--out", str(tmp_path), "--attack", args],
        timeout_s=300,
        check=False,
    )
    run = run_dir_of(proc.stdout + proc.stderr)
    summary = json.loads((run / "summary.json").read_text())
    lines = [ln for ln in (run / "logs" / "attacker.log").read_text().splitlines()
             if ln.startswith("attack: ")]  # fmt: skip
    assert lines, "the attacker printed no books"
    books = json.loads(lines[-1][len("attack: ") :])
    assert books["class"] == "ConstPosOffset" and books["kind"] == "insider"
    assert books["signing"] == "the target's valid key"
    assert books["first_s"] >= 5.0 and books["sent"]["forged"] >= 100  # 10 per second from 5 s
    assert summary["collisions"] == 0, summary
    refused = sum(summary["v2v"]["rejected"].values())
    assert refused + len(summary.get("misbehaviour", [])) > 0, summary["v2v"]
