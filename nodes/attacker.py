"""Attacker node: a rogue on the run's DDS domain that lies in one vehicle's name (issue 10).

It reads /world/state (the ground truth of every step: which step the receivers are at, the
target's true state) and the target's own beacons (/vehicle_<id>/beacon: the fields the world
does not publish, and the messages a DataReplay re-sends), and publishes what `platoon.attacks`
forges from them, on the target's beacon topic (and, for the Sybil classes, on the topics of
the identities it usurps), with the channel's QoS, so every receiver of the target takes them.

- Outsider (default): no key of the run. It signs with a key of its own making, from an
  authority the run never trusted (`--unsigned`: not at all), so signatures stop it.
- Insider (`--insider --keys DIR`): holds the target's key (principal `vehicle-<id>`) and signs
  its lies validly; only plausibility checks can stop it. It has no other key: its Sybils are
  signed with the target's. (Without `--keys`, a run started `--insecure`, it signs nothing.)

Timing: the forged beacon for step k + 1 goes out as soon as /world/state of step k arrives,
so it is on the wire before the target's own answer for that step (lockstep: two signed states
for one step, equivocation); in real time the same on the world's ticks. A DoS class floods at
`--rate-hz` on the wall clock. Nothing is sent before `--start-s` (sim time). At exit one line on
stdout, `attack: {json}`: the messages sent per kind and when.

    platoon attack --class ConstPosOffset --target 4 --insider --keys KEYS --start-s 10
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
import time
from collections import deque
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from platoon_msgs.msg import V2VBeacon, WorldState  # type: ignore[attr-defined]
from rclpy.clock import Clock, ClockType

from nodes.common import (
    Mode,
    PlatoonNode,
    ensure_loopback,
    load_config,
    ros_arguments,
    run_nodes,
)
from platoon.attacks import (
    Attack,
    AttackClass,
    Parameters,
    ReplayLine,
    Scene,
    others_of,
    parse_class,
    predicted_truth,
    sybil_identities,
)
from platoon.errors import UsageError
from platoon.security import MessageKind, create_authority, vehicle_principal
from platoon.types import Beacon, WorldSnapshot
from platoon_msgs_py.channels import BEACONS, WORLD_STATE
from platoon_msgs_py.convert import InvalidMessageError
from platoon_msgs_py.qos import Qos
from platoon_msgs_py.trust import Trust, content_bytes, wall_time_s
from tools.cli import ArgumentParser, number, seconds, usage_errors, vehicle_id, whole
from tools.isolation import RECORDER_NODE

ATTACK_PREFIX = "attack: "  #: the line the node prints at exit (the suite reads it)
FLOOD_TICK_S = 0.005  #: the flood timer's period (wall)
SPARE_IDS_FROM = 1_000_001  #: Sybil identities beyond the vehicles on the road
WORLD_SILENT_S = 5.0  #: --exit-when-done: the world has been silent this long (wall)
MAX_COPY_OFFSET_S = 0.02  #: lockstep flood: copies of a step signed at most this after its stamp
NOT_RECEIVERS = frozenset({RECORDER_NODE, "attacker"})  #: subscribers that verify nothing
RECEIVERS_EVERY_S = 1.0  #: how often (wall) a topic's receivers are counted again


class Signer:
    """How the attacker signs: with the target's key (insider), with keys of its own making
    (outsider), or not at all."""

    def __init__(self, insider: bool, keys: str | None, target: int, unsigned: bool) -> None:
        self.insider, self.unsigned = insider, unsigned
        self._own: dict[int, Trust] = {}
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        #: an insider in a run without keys (`platoon run --insecure`) has nothing to sign with
        self._target = Trust.load(keys, vehicle_principal(target)) if insider and keys else None
        self.unsigned = unsigned or (insider and not keys)
        if not insider and not unsigned:
            self._tmp = tempfile.TemporaryDirectory(prefix="platoon-attacker-")
            self._trust_for(target)  # made now rather than in the first callback

    @property
    def what(self) -> str:
        """The signing, in words (for the attack line)."""
        if self._target is not None:
            return "the target's valid key"
        return "unsigned" if self.unsigned else "a key of its own authority"

    def _trust_for(self, vid: int) -> Trust:
        trust = self._own.get(vid)
        if trust is None:
            assert self._tmp is not None
            where = Path(self._tmp.name) / str(vid)
            create_authority(where, [vehicle_principal(vid)])
            trust = self._own[vid] = Trust.load(where, vehicle_principal(vid))
            trust.verifier = None  # it only signs
        return trust

    def sign(self, msg: Any, vid: int, generation_time_s: float) -> Any:
        """Sign `msg` (claiming vehicle `vid`) as this attacker can."""
        if self._target is not None:
            return self._target.sign(msg, MessageKind.BEACON, generation_time_s)
        if self.unsigned:
            return msg
        return self._trust_for(vid).sign(msg, MessageKind.BEACON, generation_time_s)

    def close(self) -> None:
        """Remove the keys of its own making."""
        if self._tmp is not None:
            self._tmp.cleanup()


def fingerprint(msg: Any) -> bytes:
    """What tells a message apart: its signature, else its content."""
    value = bytes(np.asarray(msg.signature.value, np.uint8))
    return value if any(value) else content_bytes(msg)


class AttackerNode(PlatoonNode):
    """The rogue: a thin shell around `platoon.attacks.Attack`."""

    def __init__(
        self,
        attack: Attack,
        target: int,
        mode: Mode,
        signer: Signer,
        *,
        start_s: float = 0.0,
        stop_s: float = math.inf,
        step_s: float | None = None,
        **kwargs: object,
    ) -> None:
        super().__init__("attacker", **kwargs)  # type: ignore[arg-type]
        self.attack, self.target, self.mode, self.signer = attack, target, mode, signer
        self.start_s, self.stop_s, self.step_s = start_s, stop_s, step_s
        self.lockstep = mode is Mode.LOCKSTEP
        self.sent = {"forged": 0, "sybil": 0, "replayed": 0, "flood": 0}
        self.sent_per_s: dict[int, int] = {}
        self.deliveries = 0  #: the receivers each message was sent to, summed
        self._receivers: dict[int, tuple[float, int]] = {}  # vid -> (when counted, how many)
        self.first_s: float | None = None
        self.last_s: float | None = None
        self.sybil_ids: list[int] = []
        self.done = False
        self._snapshot: WorldSnapshot | None = None
        self._scene: Scene | None = None
        self._genuine: Beacon | None = None
        self._seen_target = False
        self._world_seen = 0.0
        self._mine: set[bytes] = set()
        self._mine_order: deque[bytes] = deque()
        self._pubs: dict[int, Any] = {}
        self._copies = (0, 0)  # (step, copies of it sent): lockstep flood signing times
        self._flood_started: float | None = None
        self._replays: ReplayLine[Any] | None = None
        # Volatile subscriptions: no history of past steps delivered on joining, only news.
        state_qos = Qos(10, reliable=True, transient_local=False).profile()
        self.create_subscription(WorldState, WORLD_STATE.topic, self._on_state, state_qos)
        heard_qos = Qos(64, reliable=self.lockstep, transient_local=False).profile()
        self._heard = self.create_subscription(
            V2VBeacon, BEACONS.topic_for(target), self._on_target_beacon, heard_qos
        )
        self._pub(target)
        if attack.kind.flood:
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(FLOOD_TICK_S, self._flood, clock=steady)

    # ---- inputs -------------------------------------------------------------------------------
    def _on_target_beacon(self, msg: V2VBeacon) -> None:
        """The target's own beacon (ours come back too: skipped by their fingerprint)."""
        if fingerprint(msg) in self._mine:
            return
        try:
            beacon = BEACONS.from_msg(msg)
        except InvalidMessageError:
            return
        if beacon.vehicle_id != self.target or beacon.seq == 0:
            return
        if self._genuine is None or beacon.step >= self._genuine.step:
            self._genuine = beacon
        if self._replays is not None:
            self._replays.add(beacon.step, msg)

    def _on_state(self, msg: WorldState) -> None:
        try:
            snapshot = WORLD_STATE.from_msg(msg)
        except InvalidMessageError:
            return
        if self._snapshot is not None and snapshot.step <= self._snapshot.step:
            return
        self._snapshot, self._world_seen = snapshot, time.monotonic()
        step_s = self.step_s or (snapshot.stamp_s / snapshot.step if snapshot.step else None)
        if step_s is None or step_s <= 0.0:
            return
        if self.attack.kind.replays and self._replays is None:
            lag = max(round(self.attack.params.replay_lag_s / step_s), 1)
            self._replays = ReplayLine(lag)
        truth = predicted_truth(snapshot, self.target, step_s, self._genuine)
        if truth is None:
            self.done = self.done or self._seen_target  # it left the road
            self._scene = None
            return
        self._seen_target = True
        self.attack.observe(truth)
        if not self.start_s <= truth.stamp_s < self.stop_s:
            self._scene = None
            return
        kind = self.attack.kind
        others = others_of(snapshot, self.target, step_s) if kind.disruptive else ()
        if kind.sybil:
            count = self.attack.params.sybils
            self.sybil_ids = sybil_identities(snapshot, self.target, count, SPARE_IDS_FROM)
        self._scene = Scene(truth, others, tuple(self.sybil_ids))
        if kind.flood:
            return  # the flood timer sends
        for beacon in self.attack.forge(self._scene):
            self._send(beacon, "forged" if beacon.vehicle_id == self.target else "sybil")
        if self._replays is not None:
            old = self._replays.due(truth.step)
            if old is not None:
                self._replay(old, truth.stamp_s)

    # ---- outputs ------------------------------------------------------------------------------
    def _pub(self, vid: int) -> Any:
        pub = self._pubs.get(vid)
        if pub is None:
            pub = self.create_publisher(
                V2VBeacon, BEACONS.topic_for(vid), BEACONS.profile(self.lockstep)
            )
            self._pubs[vid] = pub
        return pub

    def _generation_time_s(self, stamp_s: float, copy: int = 0) -> float:
        """Lockstep: the beacon's stamp (flood copies a microsecond apart, so that no two are
        the same signed bytes); real time: the system clock."""
        if not self.lockstep:
            return wall_time_s()
        return stamp_s + min(copy * 1e-6, MAX_COPY_OFFSET_S)

    def _send(self, beacon: Beacon, what: str, copy: int = 0) -> None:
        try:
            msg = BEACONS.to_msg(beacon)
        except InvalidMessageError as exc:
            self.get_logger().warning(f"could not forge: {exc}", throttle_duration_sec=5.0)
            return
        self.signer.sign(msg, beacon.vehicle_id, self._generation_time_s(beacon.stamp_s, copy))
        self._publish(msg, beacon.vehicle_id, what, beacon.stamp_s)

    def _replay(self, captured: Any, now_stamp_s: float) -> None:
        """DataReplay: an outsider re-sends the captured message as it was (its signature
        too); an insider signs the old content anew, so that no replay cache knows it."""
        msg = captured
        if self.signer.insider:
            msg = BEACONS.to_msg(BEACONS.from_msg(captured))
            self.signer.sign(msg, self.target, self._generation_time_s(now_stamp_s))
        self._publish(msg, self.target, "replayed", now_stamp_s)

    def _publish(self, msg: Any, vid: int, what: str, stamp_s: float) -> None:
        if not self.attack.kind.flood:  # a flood does not listen (so it does not hear itself)
            key = fingerprint(msg)
            self._mine.add(key)
            self._mine_order.append(key)
            if len(self._mine_order) > 4096:
                self._mine.discard(self._mine_order.popleft())
        self._pub(vid).publish(msg)
        self.deliveries += self._receivers_of(vid)
        self.sent[what] += 1
        second = int(stamp_s)
        self.sent_per_s[second] = self.sent_per_s.get(second, 0) + 1
        self.first_s = stamp_s if self.first_s is None else self.first_s
        self.last_s = stamp_s

    def _receivers_of(self, vid: int) -> int:
        """The nodes that take `vid`'s beacons and may verify them: every subscriber of its
        topic but the recorder and this node (the world, the CAV behind), counted once a
        second."""
        now = time.monotonic()
        counted = self._receivers.get(vid)
        if counted is None or now - counted[0] > RECEIVERS_EVERY_S:
            infos = self.get_subscriptions_info_by_topic(BEACONS.topic_for(vid))
            counted = (now, sum(1 for i in infos if i.node_name not in NOT_RECEIVERS))
            self._receivers[vid] = counted
        return counted[1]

    def _flood(self) -> None:
        """A DoS class: as many messages as `dos_rate_hz` asks for since the flood began
        (at most a fiftieth of a second's worth per tick, so the node keeps reading)."""
        scene = self._scene
        if scene is None:
            return
        now = time.monotonic()
        if self._flood_started is None:
            self._flood_started = now
            self.destroy_subscription(self._heard)  # from now on the fields are carried on
        rate = self.attack.params.dos_rate_hz
        due = int(rate * (now - self._flood_started)) - self.sent["flood"]
        for _ in range(min(due, max(int(rate / 50.0), 1))):
            step, copies = self._copies
            copies = copies + 1 if step == scene.truth.step else 0
            self._copies = (scene.truth.step, copies)
            for beacon in self.attack.forge(scene):
                self._send(beacon, "flood", copies)

    # ---- the books ----------------------------------------------------------------------------
    def world_silent(self) -> bool:
        """The world was heard and has been silent for WORLD_SILENT_S (the run is over)."""
        return self._world_seen > 0 and time.monotonic() - self._world_seen > WORLD_SILENT_S

    def books(self, insider: bool, seed: int) -> dict[str, Any]:
        """What the attack line says: the messages sent per kind, and when (sim time)."""
        kind = self.attack.kind
        out: dict[str, Any] = {
            "class": kind.title,
            "id": int(kind),
            "target": self.target,
            "kind": "insider" if insider else "outsider",
            "signing": self.signer.what,
            "mode": str(self.mode),
            "seed": seed,
            "start_s": self.start_s,
            "sent": dict(self.sent),
            "total": sum(self.sent.values()),
            "deliveries": self.deliveries,
            "first_s": self.first_s,
            "last_s": self.last_s,
            "sent_per_s": {str(k): n for k, n in sorted(self.sent_per_s.items())},
        }
        if kind.sybil:
            out["sybil_ids"] = self.sybil_ids
        if kind.flood and self._flood_started is not None:
            out["flood_rate_hz"] = round(
                self.sent["flood"] / max(time.monotonic() - self._flood_started, 1e-9), 1
            )
        if self.attack.stopped_at is not None:
            out["stopped_at_s"] = self.attack.stopped_at.stamp_s
        return out


def _parameter(text: str) -> tuple[str, float]:
    """`--param NAME=VALUE`: one of `platoon.attacks.Parameters`' fields."""
    name, _, value = text.partition("=")
    known = {f.name for f in fields(Parameters)}
    if name not in known:
        raise UsageError(f"--param {text[:40]!r}: NAME must be one of {', '.join(sorted(known))}")
    try:
        return name, float(value)
    except ValueError:
        raise UsageError(f"--param {text[:40]!r}: VALUE must be a number") from None


def build_parser() -> ArgumentParser:
    """`platoon attack`'s arguments (bad ones: one line, exit 2)."""
    parser = ArgumentParser(prog="platoon attack", description=(__doc__ or "").splitlines()[0])
    parser.add_argument(
        "--class", dest="attack", required=True, metavar="NAME|ID",
        help="the F2MD attack class: " + ", ".join(f"{c.value} {c.title}" for c in AttackClass),
    )  # fmt: skip
    parser.add_argument("--target", type=vehicle_id, required=True, help="the vehicle to lie for")
    who = parser.add_mutually_exclusive_group()
    who.add_argument("--insider", action="store_true", help="sign with the target's key (--keys)")
    who.add_argument("--outsider", action="store_true", help="no valid key (the default)")
    parser.add_argument("--unsigned", action="store_true", help="outsider: send unsigned")
    parser.add_argument("--keys", metavar="DIR", help="the run's key directory (insider)")
    parser.add_argument("--mode", choices=[m.value for m in Mode], default=Mode.LOCKSTEP.value)
    parser.add_argument("--scenario", help="the run's scenario (the road's length, the step)")
    parser.add_argument(
        "--start-s", type=seconds(0.0, 1e6), default=0.0, help="sim time to start, s (0)"
    )
    parser.add_argument("--stop-s", type=seconds(0.0, 1e6), help="sim time to stop, s (never)")
    parser.add_argument(
        "--rate-hz", type=number(1.0, 1e6, "a rate of {lo:g} to {hi:g} Hz"),
        help="DoS classes: messages per second (default 5000)",
    )  # fmt: skip
    parser.add_argument("--seed", type=whole(0, 2**31 - 1), default=1, help="the lies' seed (1)")
    parser.add_argument(
        "--sybils", type=whole(1, 100), help="Sybil classes: identities besides the target (5)"
    )
    parser.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE",
        help="set a parameter of platoon.attacks.Parameters (pos_offset_m=70, ...)",
    )  # fmt: skip
    parser.add_argument(
        "--exit-when-done",
        action="store_true",
        help="exit once the target has left the road or the world has gone silent",
    )
    return parser


def attack_of(args: Any) -> tuple[Attack, float | None]:
    """The attack the arguments ask for, and the scenario's step (None: from /world/state)."""
    try:
        kind = parse_class(args.attack)
    except ValueError as exc:
        raise UsageError(f"argument --class: {exc}") from None
    overrides = dict(_parameter(p) for p in args.param)
    if args.rate_hz is not None:
        if not kind.flood:
            raise UsageError(f"--rate-hz: only for the DoS classes, not {kind.title}")
        overrides["dos_rate_hz"] = args.rate_hz
    if args.sybils is not None:
        if not kind.sybil:
            raise UsageError(f"--sybils: only for the Sybil classes, not {kind.title}")
        overrides["sybils"] = args.sybils
    step_s = None
    params = Parameters()
    if args.scenario is not None:
        config = load_config(args.scenario)
        params = replace(params, road_length_m=config.corridor.length_m)
        step_s = config.model.step_s
    ints = {"delay_beacons", "sybils"}
    try:
        typed = {k: (round(v) if k in ints else v) for k, v in overrides.items()}
        params = replace(params, **typed)  # type: ignore[arg-type]
    except ValueError as exc:
        raise UsageError(f"--param: {exc}") from None
    return Attack(kind, params, args.seed), step_s


@usage_errors
def main(argv: list[str] | None = None) -> int:
    """`platoon attack`: one attacker node; prints its books at exit."""
    ensure_loopback()
    args_without_ros = ros_arguments(sys.argv if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(args_without_ros[1:] if argv is None else args_without_ros)
    if args.insider and args.unsigned:
        parser.error("--unsigned: only for an outsider")
    if args.stop_s is not None and args.stop_s <= args.start_s:
        parser.error("--stop-s must be after --start-s")
    attack, step_s = attack_of(args)
    if args.insider and args.keys is None:
        print(
            "platoon: note: --insider without --keys (an --insecure run): unsigned",
            file=sys.stderr,
        )
    signer = Signer(args.insider, args.keys, args.target, args.unsigned)
    rclpy.init(args=argv)
    node = AttackerNode(
        attack,
        args.target,
        Mode(args.mode),
        signer,
        start_s=args.start_s,
        stop_s=math.inf if args.stop_s is None else args.stop_s,
        step_s=step_s,
    )

    def drive(executor: rclpy.executors.Executor) -> int:
        while rclpy.ok() and not (args.exit_when_done and (node.done or node.world_silent())):
            executor.spin_once(timeout_sec=0.1)
        return 0

    books = node.books(args.insider, args.seed)
    try:
        code = run_nodes([node], drive)
        books = node.books(args.insider, args.seed)
    finally:
        signer.close()
        print(ATTACK_PREFIX + json.dumps(books, sort_keys=True), flush=True)
    return code
