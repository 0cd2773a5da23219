"""Replay a recording: every message's CDR bytes on its topic, paced by log time, with a /clock.

Run: ``python -m nodes.replay RUN_DIR [--rate R] [--topics T ...] [--exclude T ...]
[--no-clock] [--wait-for-subscribers N [--wait-timeout-s S]]``.

- Messages go out in log-time order, each on its recorded topic with the QoS its channel's
  ``offered_qos_profiles`` names (without them, the channel table's for one of the system's
  topics; :func:`replay_profile`). A volatile publisher keeps a deeper history
  (:data:`VOLATILE_MIN_DEPTH`; local, no effect on matching), so that a fast replay can still
  resend what a reliable subscriber missed. Before exiting, replay waits (at most
  :data:`FINAL_ACK_TIMEOUT_S`) until reliable subscribers have acknowledged everything; with
  Fast DDS that takes up to one heartbeat period (about 3 s).
- Pacing: message k is sent ``(log_k - log_0) / R`` wall seconds after the start; ``--rate 0``
  sends as fast as possible.
- ``/clock``: if the recording has ``/clock`` and it is replayed, those messages are the clock;
  otherwise a ``rosgraph_msgs/Clock`` with the log time is published before the first message
  of each new log time. ``--no-clock`` publishes no ``/clock`` at all (not even a recorded one),
  for subscribers that run their own.
- ``--wait-for-subscribers N``: before starting, wait until every selected topic has at least
  N matched subscriptions (at most ``--wait-timeout-s``, default 5 s; then it starts anyway,
  with a warning).

Exit 0 at the end (130 on SIGINT, 143 on SIGTERM); bad arguments or an unreadable run: one line
``platoon: error: ...`` on stderr and exit 2. A recording cut short (its recorder killed) is
replayed as far as it goes, after one line on stderr saying what was read and how to finish the
file; one with no message at all is refused (exit 2).
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from types import FrameType
from typing import Any

import yaml

from platoon.errors import EXIT_INTERRUPTED, EXIT_TERMINATED, RecordingError, UsageError
from platoon_msgs_py import channels, qos
from platoon_msgs_py.channels import CLOCK, WORLD_STATE
from tools.cli import ArgumentParser, usage_errors
from tools.runfile import RunReader

__all__ = ["main", "profile_from_offered", "replay_profile"]

FINAL_ACK_TIMEOUT_S = 4.0
"""Longest wait at the end for reliable subscribers to acknowledge every message."""
VOLATILE_MIN_DEPTH = 5000
"""Keep-last depth of a volatile replay publisher, at least (local; no effect on matching)."""

_INFINITE_NS = 0x7FFF_FFFF_FFFF_FFFF


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="platoon replay", description="Replay a recorded run onto its topics.")
    p.add_argument("run", metavar="RUN_DIR", help="run directory (or its run.mcap)")
    p.add_argument(
        "--rate",
        type=float,
        default=1.0,
        help="speed factor (default 1.0; 0 = as fast as possible)",
    )
    p.add_argument("--topics", nargs="+", metavar="T", help="replay only these topics")
    p.add_argument("--exclude", nargs="+", metavar="T", default=[], help="do not replay these")
    p.add_argument("--no-clock", action="store_true", help="publish no /clock at all")
    p.add_argument(
        "--wait-for-subscribers",
        type=int,
        default=0,
        metavar="N",
        help="first wait until every replayed topic has N subscribers",
    )
    p.add_argument(
        "--wait-timeout-s",
        type=float,
        default=5.0,
        metavar="S",
        help="longest wait for subscribers, s (default 5)",
    )
    return p


# --- QoS from the recording ------------------------------------------------------------------


def _enum(value: Any, names: Mapping[str, Any], enum: Any, default: Any) -> Any:
    if isinstance(value, bool):
        return default
    if isinstance(value, int):
        try:
            return enum(value)
        except ValueError:
            return default
    if isinstance(value, str):
        return names.get(value.lower(), default)
    return default


def _duration(value: Any) -> Any:
    from rclpy.duration import Duration

    if isinstance(value, Mapping):
        ns = int(value.get("sec", 0)) * 1_000_000_000 + int(value.get("nsec", 0))
    elif isinstance(value, int) and not isinstance(value, bool):
        ns = value
    else:
        ns = 0
    if ns <= 0 or ns >= _INFINITE_NS or ns >= 2**63 - 1:
        return Duration()  # unspecified: the middleware's default (infinite)
    return Duration(nanoseconds=ns)


def profile_from_offered(items: list[Mapping[str, Any]]) -> Any:
    """A ``QoSProfile`` from rosbag2 ``offered_qos_profiles`` (parsed YAML, one per publisher).

    Like ``ros2 bag play``: reliable only if every publisher was, transient local only if every
    publisher was; the rest from the first profile. An empty list gives reliable, volatile,
    keep last 10.
    """
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        LivelinessPolicy,
        QoSProfile,
        ReliabilityPolicy,
    )

    history_names = {"keep_last": HistoryPolicy.KEEP_LAST, "keep_all": HistoryPolicy.KEEP_ALL}
    reliability_names = {
        "reliable": ReliabilityPolicy.RELIABLE,
        "best_effort": ReliabilityPolicy.BEST_EFFORT,
    }
    durability_names = {
        "volatile": DurabilityPolicy.VOLATILE,
        "transient_local": DurabilityPolicy.TRANSIENT_LOCAL,
    }
    liveliness_names = {
        "automatic": LivelinessPolicy.AUTOMATIC,
        "manual_by_topic": LivelinessPolicy.MANUAL_BY_TOPIC,
    }
    if not items:
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=10,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
    first = items[0]
    reliabilities = [
        _enum(
            i.get("reliability"), reliability_names, ReliabilityPolicy, ReliabilityPolicy.RELIABLE
        )
        for i in items
    ]
    durabilities = [
        _enum(i.get("durability"), durability_names, DurabilityPolicy, DurabilityPolicy.VOLATILE)
        for i in items
    ]
    reliable = all(r == ReliabilityPolicy.RELIABLE for r in reliabilities)
    transient = all(d == DurabilityPolicy.TRANSIENT_LOCAL for d in durabilities)
    history = _enum(first.get("history"), history_names, HistoryPolicy, HistoryPolicy.KEEP_LAST)
    if history not in (HistoryPolicy.KEEP_LAST, HistoryPolicy.KEEP_ALL):
        history = HistoryPolicy.KEEP_LAST
    depth = first.get("depth", 10)
    depth = depth if isinstance(depth, int) and not isinstance(depth, bool) and depth > 0 else 10
    liveliness = _enum(
        first.get("liveliness"), liveliness_names, LivelinessPolicy, LivelinessPolicy.AUTOMATIC
    )
    if liveliness not in (LivelinessPolicy.AUTOMATIC, LivelinessPolicy.MANUAL_BY_TOPIC):
        liveliness = LivelinessPolicy.AUTOMATIC
    return QoSProfile(
        history=history,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
        deadline=_duration(first.get("deadline")),
        lifespan=_duration(first.get("lifespan")),
        liveliness=liveliness,
        liveliness_lease_duration=_duration(first.get("liveliness_lease_duration")),
        avoid_ros_namespace_conventions=bool(first.get("avoid_ros_namespace_conventions", False)),
    )


def _offered(metadata: Mapping[str, str]) -> list[Mapping[str, Any]]:
    text = metadata.get("offered_qos_profiles", "")
    try:
        loaded = yaml.safe_load(text) if text.strip() else []
    except yaml.YAMLError:
        return []
    return [i for i in loaded if isinstance(i, Mapping)] if isinstance(loaded, list) else []


def replay_profile(topic: str, metadata: Mapping[str, str]) -> Any:
    """The QoS to replay a channel with: what its publishers offered, else (a recording
    without QoS metadata) the channel table's lockstep QoS for one of our topics."""
    offered = _offered(metadata)
    channel = channels.of_topic(topic)
    if not offered and channel is not None:
        offered = [qos.offered_qos_dict(channel.qos)]
    return profile_from_offered(offered)


def _message_class(msgtype: str) -> Any:
    try:
        package, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ValueError, ImportError, AttributeError) as exc:
        raise UsageError(f"cannot publish type {msgtype!r}: {exc}") from None


# --- replay ----------------------------------------------------------------------------------


def _select(reader: RunReader, args: argparse.Namespace) -> list[str]:
    recorded = reader.topics
    if args.topics:
        unknown = [t for t in args.topics if t not in recorded]
        if unknown:
            have = ", ".join(sorted(recorded)) or "none"
            raise UsageError(f"--topics: not in the recording: {', '.join(unknown)} (has: {have})")
        selected = [t for t in recorded if t in set(args.topics)]
    else:
        selected = list(recorded)
    excluded = set(args.exclude)
    if args.no_clock:
        excluded.add(CLOCK.topic)
    return [t for t in selected if t not in excluded]


def _run(args: argparse.Namespace, reader: RunReader, selected: list[str]) -> int:
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock

    stop = threading.Event()

    stopped_by: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stopped_by.append(signum)
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=["replay"], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("platoon_replay")
    try:
        publishers: dict[int, Any] = {}
        by_topic: dict[str, Any] = {}
        for cid, channel in reader.channels.items():
            if channel.topic not in selected:
                continue
            profile = replay_profile(channel.topic, channel.metadata)
            if profile.durability == DurabilityPolicy.VOLATILE:
                profile.depth = max(profile.depth, VOLATILE_MIN_DEPTH)
            if channel.topic not in by_topic:
                cls = _message_class(reader.msgtype(channel))
                by_topic[channel.topic] = node.create_publisher(cls, channel.topic, profile)
            publishers[cid] = by_topic[channel.topic]
        own_clock = not args.no_clock and CLOCK.topic not in by_topic
        clock_pub = None
        if own_clock:
            clock_qos = CLOCK.profile()
            clock_profile = QoSProfile(
                history=clock_qos.history,
                depth=clock_qos.depth
                if clock_qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
                else max(clock_qos.depth, VOLATILE_MIN_DEPTH),
                reliability=clock_qos.reliability,
                durability=clock_qos.durability,
            )
            clock_pub = node.create_publisher(Clock, CLOCK.topic, clock_profile)

        all_pubs = list(by_topic.values()) + ([clock_pub] if clock_pub is not None else [])
        if args.wait_for_subscribers > 0 and all_pubs:
            deadline = time.monotonic() + args.wait_timeout_s
            waiting = list(by_topic.items())
            if clock_pub is not None:
                waiting.append((CLOCK.topic, clock_pub))
            while not stop.is_set():
                short = [
                    t for t, p in waiting if p.get_subscription_count() < args.wait_for_subscribers
                ]
                if not short:
                    break
                if time.monotonic() >= deadline:
                    print(
                        f"replay: warning: fewer than {args.wait_for_subscribers} subscribers "
                        f"after {args.wait_timeout_s:g} s on: {', '.join(short)}; starting anyway",
                        file=sys.stderr,
                        flush=True,
                    )
                    break
                stop.wait(0.02)

        sent = 0
        clock_msg = Clock()
        last_clock: int | None = None
        first_log: int | None = None
        started = time.monotonic()
        for channel, message in reader.messages(selected):
            if stop.is_set():
                break
            if first_log is None:
                first_log = message.log_time
                started = time.monotonic()
            if args.rate > 0:
                delay = (
                    started + (message.log_time - first_log) / 1e9 / args.rate - time.monotonic()
                )
                if delay > 0 and stop.wait(delay):
                    break
            if clock_pub is not None and message.log_time != last_clock:
                last_clock = message.log_time
                clock_msg.clock.sec, clock_msg.clock.nanosec = divmod(
                    message.log_time, 1_000_000_000
                )
                clock_pub.publish(clock_msg)
            publishers[channel.id].publish(bytes(message.data))
            sent += 1
        elapsed = time.monotonic() - started
        deadline = time.monotonic() + FINAL_ACK_TIMEOUT_S
        for p in all_pubs:
            if stop.is_set():
                break
            remaining = max(0.0, deadline - time.monotonic())
            p.wait_for_all_acked(Duration(seconds=remaining))
        print(f"replay: {sent} messages in {elapsed:.2f} s", flush=True)
        if not stop.is_set():
            return 0
        return EXIT_TERMINATED if signal.SIGTERM in stopped_by else EXIT_INTERRUPTED
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)


@usage_errors
def main(argv: list[str] | None = None) -> int:
    """``replay RUN_DIR [options]``; see the module docstring."""
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    if not args.rate >= 0:
        raise UsageError("--rate: must be >= 0")
    if args.wait_for_subscribers < 0:
        raise UsageError("--wait-for-subscribers: must be >= 0")
    if not args.wait_timeout_s >= 0:
        raise UsageError("--wait-timeout-s: must be >= 0")
    try:
        reader = RunReader(Path(args.run))  # a missing or unreadable run: RecordingError
    except OSError as exc:
        raise UsageError(f"{args.run}: cannot read: {exc.strerror or exc}") from None
    _check_usable(reader)
    selected = _select(reader, args)
    return _run(args, reader, selected)


def _check_usable(reader: RunReader) -> None:
    """One line on a recording cut short; a `RecordingError` (exit 2) for one with nothing."""
    if reader.message_count == 0:
        why = f" ({reader.path.name} {reader.cut})" if reader.cut else ""
        raise RecordingError(f"{reader.path}: nothing to replay: no messages{why}")
    if not reader.finished:
        steps = sum(
            n
            for cid, n in reader.message_counts.items()
            if reader.channels[cid].topic == WORLD_STATE.topic
        )
        print(
            f"replay: read {reader.message_count} messages ({steps} steps) of an unknown number; "
            f"{reader.repair_hint()}",
            file=sys.stderr,
            flush=True,
        )


if __name__ == "__main__":
    sys.exit(main())
