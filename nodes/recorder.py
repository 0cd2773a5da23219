"""The recorder: every topic of the system, as it travels on the wire, into ``RUN_DIR/run.mcap``.

Run: ``python -m nodes.recorder --out RUN_DIR [--lockstep | --realtime] [--flush-s 1.0]``.
It prints ``recorder: ready`` (flushed) on stdout once it subscribes, and finishes the file
cleanly (summary, footer, ``metadata.yaml``) on SIGINT (exit 0) or SIGTERM (exit 143).

- Topics: every channel of :mod:`platoon_msgs_py.channels` (the fleet-wide ones, ``/clock``
  among them, from the start; the per-vehicle ``/vehicle_<id>/...`` ones as they appear in the
  graph, checked every :data:`DISCOVERY_PERIOD_S`).
- QoS: each topic is subscribed as its publishers offer (:func:`offered_profile`, the channel's
  QoS; ``--lockstep`` or ``--realtime`` says which, where the two differ, as for beacons and
  sensing): reliable where they are reliable, so a lockstep recording has every message,
  transient local for the latched platoon status. If the publishers found in the graph offer
  less (a best-effort or volatile publisher), the subscription is remade to match them.
- Bytes: raw subscriptions, so the file holds exactly the CDR that was sent (never
  ``serialize_message`` output, which has junk padding with these wheels).
- Times: log time and publish time are the sim time of the latest ``/clock`` received
  (0 before the first); the sequence counts the messages of each channel from 0.
- Robustness: a chunk is closed and written to the OS after every ``/world/state`` (once per
  step) and at least every ``--flush-s`` seconds (wall), so a SIGKILL loses at most the step in
  flight (in lockstep, where steps are paced by the nodes; in real time about 0.1 s) and the
  file stays readable up to there by a streaming reader; :func:`repair` then turns it into a
  complete recording.

The file format and :func:`repair` live in :mod:`tools.runfile` (ROS-free).
"""

from __future__ import annotations

import argparse
import importlib
import signal
import struct
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription

from nodes.common import PlatoonNode, ros_arguments
from platoon.errors import EXIT_TERMINATED, UsageError
from platoon_msgs_py import channels, qos
from tools.cli import ArgumentParser, seconds, usage_errors
from tools.isolation import RECORDER_NODE
from tools.runfile import RUN_MCAP, RunWriter, repair

__all__ = ["READY_LINE", "Recorder", "RunWriter", "main", "offered_profile", "repair"]

READY_LINE = "recorder: ready"
"""Printed (and flushed) on stdout once the recorder is subscribed."""

DISCOVERY_PERIOD_S = 0.5
"""How often the graph is checked for new per-vehicle topics and for publishers' QoS."""

POLICY_CHECKS_PER_PERIOD = 50
"""Topics whose publishers' QoS one check looks at, in turn: a graph query each, so a fleet of
500 CAVs (2,500 topics) is gone through in 25 s instead of every check taking all of them."""

SUBSCRIPTION_DEPTH = 5000
"""Keep-last depth of every recorder subscription: messages it may fall behind by."""

DRAIN_S = 1.0
"""On a stop, messages still arriving are taken for at most this long before closing."""


def _keep_last(depth: int, reliability: Any, durability: Any) -> QoSProfile:
    profile: QoSProfile = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=reliability,
        durability=durability,
    )
    return profile


def offered_profile(topic: str, *, lockstep: bool) -> QoSProfile | None:
    """The QoS the system's publishers of ``topic`` use (its channel's), or None if not ours."""
    channel = channels.of_topic(topic)
    return None if channel is None else channel.profile(lockstep)


def _with_policies(profile: QoSProfile, reliability: Any, durability: Any) -> QoSProfile:
    """A copy of ``profile`` with another reliability and durability."""
    copy: QoSProfile = QoSProfile(
        history=profile.history,
        depth=profile.depth,
        reliability=reliability,
        durability=durability,
        deadline=profile.deadline,
        lifespan=profile.lifespan,
        liveliness=profile.liveliness,
        liveliness_lease_duration=profile.liveliness_lease_duration,
        avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions,
    )
    return copy


def _message_class(msgtype: str) -> Any:
    """The generated class of ``pkg/msg/Type``."""
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def clock_ns(data: bytes) -> int:
    """Nanoseconds of a ``rosgraph_msgs/msg/Clock`` in CDR (sec int32, nanosec uint32)."""
    fmt = "<iI" if data[1] else ">iI"
    sec, nanosec = struct.unpack_from(fmt, data, 4)
    return int(sec) * 1_000_000_000 + int(nanosec)


@dataclass
class _Topic:
    name: str
    msgtype: str
    expected: QoSProfile
    subscription: Subscription | None = None
    reliable: bool = True
    transient: bool = False
    channel_id: int | None = None


class Recorder(PlatoonNode):
    """Subscribes raw to every topic of the system; writes what arrives to a :class:`RunWriter`."""

    def __init__(
        self,
        writer: RunWriter,
        *,
        lockstep: bool = True,
        flush_s: float = 1.0,
        context: Any = None,
    ) -> None:
        super().__init__(RECORDER_NODE, context=context)
        self._writer = writer
        self._lockstep = lockstep
        self._flush_s = flush_s
        self._topics: dict[str, _Topic] = {}
        self._policy_turn = 0  # where the next check of publishers' QoS starts
        self._skipped: set[str] = set()
        self._now_ns = 0
        self._last_flush = time.monotonic()
        self.received = 0
        """Messages received (and written) so far."""
        for channel in channels.FIXED:
            self._add_topic(channel.topic, channel.type_name)
        self._discover()
        self.create_timer(DISCOVERY_PERIOD_S, self._discover)
        self.create_timer(flush_s, self._flush)

    # --- topics ------------------------------------------------------------------------------

    def _add_topic(self, name: str, msgtype: str) -> None:
        expected = offered_profile(name, lockstep=self._lockstep)
        if expected is None:
            return
        state = _Topic(name, msgtype, expected)
        self._topics[name] = state
        reliable, transient = self._wanted_policies(state)
        self._subscribe(state, reliable, transient)

    def _subscribe(self, state: _Topic, reliable: bool, transient: bool) -> None:
        if state.subscription is not None:
            self.destroy_subscription(state.subscription)
        profile = _keep_last(
            max(SUBSCRIPTION_DEPTH, state.expected.depth),
            ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
        )

        def callback(data: bytes, state: _Topic = state) -> None:
            self._on_message(state, data)

        state.subscription = self.create_subscription(
            _message_class(state.msgtype), state.name, callback, profile, raw=True
        )
        state.reliable, state.transient = reliable, transient

    def _wanted_policies(self, state: _Topic) -> tuple[bool, bool]:
        """(reliable, transient local) that every publisher of the topic can serve."""
        reliable = state.expected.reliability == ReliabilityPolicy.RELIABLE
        transient = state.expected.durability == DurabilityPolicy.TRANSIENT_LOCAL
        infos = self.get_publishers_info_by_topic(state.name)
        if infos:
            reliable = reliable and all(
                i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos
            )
            transient = transient and all(
                i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos
            )
        return reliable, transient

    def _discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self._topics or name in self._skipped:
                continue
            channel = channels.of_topic(name)
            if channel is None:
                self._skipped.add(name)
                continue
            msgtype = channel.type_name
            if msgtype not in types:
                self.get_logger().warning(
                    f"not recording {name}: type {', '.join(types)}, expected {msgtype}"
                )
                self._skipped.add(name)
                continue
            self._add_topic(name, msgtype)
        # Publishers that offer less than the system's profile (best effort, volatile) cannot
        # serve the subscription made for it: subscribe again as they allow.
        states = list(self._topics.values())
        start = self._policy_turn % max(len(states), 1)
        turn = (states[start:] + states[:start])[:POLICY_CHECKS_PER_PERIOD]
        self._policy_turn = start + len(turn)
        for state in turn:
            if not (state.reliable or state.transient):
                continue
            wanted = self._wanted_policies(state)
            if wanted != (state.reliable, state.transient):
                self.get_logger().warning(
                    f"{state.name}: publishers offer "
                    f"{'reliable' if wanted[0] else 'best effort'}, "
                    f"{'transient local' if wanted[1] else 'volatile'}: subscribing again"
                )
                self._subscribe(state, *wanted)

    # --- messages ----------------------------------------------------------------------------

    def _offered_yaml(self, state: _Topic) -> str:
        """What the publishers offer: the system's profile with each publisher's policies."""
        profiles: list[QoSProfile] = []
        seen: set[tuple[int, int]] = set()
        for info in self.get_publishers_info_by_topic(state.name):
            key = (int(info.qos_profile.reliability), int(info.qos_profile.durability))
            if key not in seen:
                seen.add(key)
                profiles.append(_with_policies(state.expected, *key))
        return qos.offered_qos_yaml(profiles or [state.expected])

    def _on_message(self, state: _Topic, data: bytes) -> None:
        if state.name == channels.CLOCK.topic:
            try:
                self._now_ns = clock_ns(data)
            except (struct.error, IndexError):
                self.get_logger().warning("/clock: undecodable message, time kept")
        if state.channel_id is None:
            state.channel_id = self._writer.add_channel(
                state.name, state.msgtype, offered_qos_yaml=self._offered_yaml(state)
            )
        self._writer.write(state.channel_id, self._now_ns, data)
        self.received += 1
        if state.name == channels.WORLD_STATE.topic:
            self._flush()  # a step begins: everything before it, and its state, to the OS
        elif time.monotonic() - self._last_flush >= self._flush_s:
            self._flush()

    def _flush(self) -> None:
        self._last_flush = time.monotonic()
        self._writer.flush()


# --- command line ----------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog="platoon record",
        description="Record every topic of the platoon system into RUN_DIR/run.mcap.",
    )
    p.add_argument("--out", required=True, metavar="RUN_DIR", help="run directory to write")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--lockstep",
        dest="lockstep",
        action="store_true",
        default=True,
        help="beacons and sensing are published reliable (lockstep QoS; the default)",
    )
    mode.add_argument(
        "--realtime",
        dest="lockstep",
        action="store_false",
        help="beacons and sensing are published best effort (V2V QoS)",
    )
    p.add_argument(
        "--flush-s",
        type=seconds(0.01, 3600.0),
        default=1.0,
        metavar="S",
        help="close and write a chunk at least this often, wall seconds (default 1.0)",
    )
    return p


@usage_errors
def main(argv: list[str] | None = None) -> int:
    """Record until SIGINT (then exit 0) or SIGTERM (143); 2 on bad arguments."""
    full = ["recorder", *(sys.argv[1:] if argv is None else argv)]
    args = _parser().parse_args(ros_arguments(full)[1:])
    try:
        run_dir = Path(args.out)
        run_dir.mkdir(parents=True, exist_ok=True)
        writer = RunWriter(run_dir / RUN_MCAP)
    except FileExistsError:
        raise UsageError(
            f"--out {args.out}: {RUN_MCAP} exists already (one recording per run)"
        ) from None
    except OSError as exc:
        raise UsageError(f"--out {args.out}: {exc.strerror or exc}") from None

    stop = threading.Event()

    stopped_by: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stopped_by.append(signum)
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=full, signal_handler_options=SignalHandlerOptions.NO)
    node: Recorder | None = None
    try:
        node = Recorder(writer, lockstep=args.lockstep, flush_s=args.flush_s)
        executor = EventsExecutor()
        executor.add_node(node)
        print(READY_LINE, flush=True)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        # Take what is still on its way (a publisher's last messages) before closing.
        deadline = time.monotonic() + DRAIN_S
        last = -1
        while node.received != last and time.monotonic() < deadline:
            last = node.received
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
    finally:
        summary = writer.close()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
    print(
        f"recorder: {summary.message_count} messages on {len(summary.channels)} topics "
        f"-> {writer.path}",
        flush=True,
    )
    return EXIT_TERMINATED if signal.SIGTERM in stopped_by else 0


if __name__ == "__main__":
    sys.exit(main())
