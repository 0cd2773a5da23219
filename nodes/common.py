"""What every node shares: the run mode, loading the model, start-up and shutdown in the manner
of ros2/demos, and waiting on conditions while spinning."""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable, Iterable
from enum import StrEnum
from types import FrameType
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import (
    SignalHandlerOptions,
    get_current_signal_handlers_options,
    install_signal_handlers,
    uninstall_signal_handlers,
)

from platoon.agents.screening import RateLimit
from platoon.engine import Overrides, SimConfig, announced
from platoon.errors import EXIT_INTERRUPTED, EXIT_TERMINATED, ScenarioError, UsageError
from platoon.scenario import load
from platoon.security import COORDINATOR, WORLD, MessageKind
from platoon.types import VehicleClass
from platoon_msgs_py.channels import VEHICLE_PARAMS
from platoon_msgs_py.convert import InvalidMessageError
from platoon_msgs_py.trust import Trust, wall_time_s
from tools.cli import scenario_message

#: Default time to wait for a node that should answer (a CAV's beacon, the coordinator's step).
DEFAULT_TIMEOUT_S = 10.0


class Mode(StrEnum):
    """How the nodes keep time."""

    LOCKSTEP = "lockstep"  #: step k + 1 only once every live CAV has reported step k (default)
    REALTIME = "realtime"  #: every node on wall-clock timers, as on a hardware-in-the-loop rig


class PlatoonNode(Node):
    """The base of the project's nodes: publishers and subscriptions without rclpy's default
    QoS-event handlers (incompatible QoS or type, each a waitable that the executor adds to its
    wait set, checks and takes apart on every wake: 39 % of the world's CPU with 30 CAVs).
    The channel table fixes every topic's QoS, and the other end of a mismatch (a user's
    `ros2 topic echo`) still warns with its own handlers."""

    def create_publisher(self, *args: Any, **kwargs: Any) -> Any:
        kwargs.setdefault("event_callbacks", PublisherEventCallbacks(use_default_callbacks=False))
        return super().create_publisher(*args, **kwargs)

    def create_subscription(self, *args: Any, **kwargs: Any) -> Any:
        kwargs.setdefault(
            "event_callbacks", SubscriptionEventCallbacks(use_default_callbacks=False)
        )
        return super().create_subscription(*args, **kwargs)


def ensure_loopback() -> None:
    """Keep DDS discovery on this host unless the user chose otherwise (an explicit opt-in)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def load_config(path: str) -> SimConfig:
    """The scenario (single-lane or corridor), or a `UsageError` naming the bad field (one line,
    exit 2, from `tools.cli.usage_errors`)."""
    try:
        return load(path)
    except ScenarioError as exc:
        raise UsageError(scenario_message(path, exc)) from None


def announced_overrides(node: Node, msg: Any, config: SimConfig) -> tuple[int, Overrides] | None:
    """A CAV node's announced parameters (`/vehicle_<id>/params`) as overrides of its
    scenario's model, or None for a bad message (logged)."""
    try:
        params = VEHICLE_PARAMS.from_msg(msg)
    except InvalidMessageError as exc:
        node.get_logger().warning(f"ignored bad vehicle parameters: {exc}")
        return None
    vid = params.vehicle_id
    return vid, announced(config.model_of(vid, VehicleClass.CAV), params)


def ros_arguments(argv: list[str] | None) -> list[str]:
    """`argv` without its ROS arguments (those after `--ros-args`), or a `UsageError` naming the
    bad ROS argument (before `rclpy.init`, which would log it on more lines)."""
    try:
        return list(rclpy.utilities.remove_ros_args(argv))
    except RuntimeError as exc:  # rclpy's UnknownROSArgsError, RCLInvalidROSArgsError
        text = str(exc).split(", at /")[0]
        if type(exc).__name__ == "UnknownROSArgsError":
            text = f"unknown ROS arguments {text} (the node's own go before --ros-args)"
        raise UsageError(f"--ros-args: {text}") from None


def describe(
    text: str, *, read_only: bool = False, range_: tuple[float, float] | None = None
) -> ParameterDescriptor:
    """A parameter descriptor (every parameter of the nodes is declared with one), with the
    inclusive range of a floating-point parameter if given (rclpy refuses values outside it)."""
    descriptor = ParameterDescriptor(description=text, read_only=read_only)
    if range_ is not None:
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=range_[0], to_value=range_[1], step=0.0)
        ]
    return descriptor


def spin_until(executor: Executor, done: Callable[[], bool], timeout_s: float) -> bool:
    """Run callbacks until `done()` holds or `timeout_s` (wall) passes; whether it holds."""
    deadline = time.monotonic() + timeout_s
    while not done():
        remaining = deadline - time.monotonic()
        if remaining <= 0.0:
            return False
        executor.spin_once(timeout_sec=min(remaining, 0.05))
    return True


def flush_publishers(nodes: Iterable[Node], timeout_s: float = 2.0) -> None:
    """Wait (bounded) until every reliable subscriber has acknowledged what was published, so a
    node's last messages are not lost when its process exits right after sending them."""
    deadline = time.monotonic() + timeout_s
    for node in nodes:
        for publisher in node.publishers:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return
            publisher.wait_for_all_acked(Duration(nanoseconds=int(remaining * 1e9)))


def _note_signals(seen: list[int]) -> dict[int, Any]:
    """Have rclpy's signal handlers (which shut the context down) also note in `seen` which
    signal came: they call the handler that was there before them. Returns the Python handlers
    to restore afterwards."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    options = get_current_signal_handlers_options()
    if options == SignalHandlerOptions.NO:
        return {}
    uninstall_signal_handlers()
    previous: dict[int, Any] = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for signum, handler in previous.items():

        def note(s: int, frame: FrameType | None, handler: Any = handler) -> None:
            seen.append(s)
            if callable(handler):
                handler(s, frame)  # SIGINT: Python's own, which raises KeyboardInterrupt

        signal.signal(signum, note)
    install_signal_handlers(options)
    return previous


def run_nodes(
    nodes: Iterable[Node],
    main: Callable[[Executor], int] | None = None,
    *,
    message_info: bool = False,
) -> int:
    """Spin nodes on one executor until done or Ctrl-C; destroy them and shut down cleanly.

    `main`, if given, drives the executor itself (the world's step loop) and returns the exit code.
    A signal gives 130 (SIGINT) or 143 (SIGTERM). The executor is rclpy's EventsExecutor (C++: a
    message costs 2.4x less CPU than with SingleThreadedExecutor, measured in a ping-pong),
    unless a subscription callback takes the message info (`message_info`), which only
    SingleThreadedExecutor passes (EventsExecutor raises SystemError).
    """
    executor = SingleThreadedExecutor() if message_info else EventsExecutor()
    nodes = list(nodes)
    for node in nodes:
        executor.add_node(node)
    code = 0
    seen: list[int] = []
    previous = _note_signals(seen)
    try:
        if main is not None:
            code = main(executor)
        else:
            while rclpy.ok():  # not spin(): EventsExecutor.spin() kept a core busy (platform.md)
                executor.spin_once(timeout_sec=0.1)
        flush_publishers(nodes)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = EXIT_INTERRUPTED
    except Exception:
        if rclpy.ok():
            raise
        code = EXIT_INTERRUPTED  # a signal shut the context down while a callback was set up
    finally:
        for node in nodes:
            node.destroy_node()
        executor.shutdown(timeout_sec=0.5)
        rclpy.try_shutdown()
        for signum, handler in previous.items():
            if handler is not None:
                signal.signal(signum, handler)
    if seen and code in (0, EXIT_INTERRUPTED):  # stopped by a signal, even if it ended cleanly
        code = EXIT_TERMINATED if signal.SIGTERM in seen else EXIT_INTERRUPTED
    return code


MESSAGES_PER_STEP = 3.0  #: the rate limit of a topic, messages per step of its sender
BURST_MESSAGES = 16.0  #: and the burst it allows


class Signatures:
    """A node's signing and checking on its mode's clock (`platoon_msgs_py.trust`).

    Lockstep: generation times are sim times and the world's step is the clock (`clock_s`, the
    newest sim time the node knows): the infrastructure's messages (world, coordinator) set it,
    and a vehicle's beacon may be up to two steps ahead of it (the vehicle ahead may answer
    first). Real time: the system clock, on every host (kept in sync by NTP or PTP).
    """

    def __init__(self, node: Node, trust: Trust | None, lockstep: bool, step_s: float) -> None:
        self.node = node
        self.trust = trust or Trust(None, None)
        self.lockstep = lockstep
        self.step_s = step_s
        self.clock_s = 0.0
        # 3 messages a step on each topic (a sender sends one), bursts of 16 (a new
        # subscription's history is screened by step before it gets here)
        self.limit = RateLimit(per_s=MESSAGES_PER_STEP / step_s, burst=BURST_MESSAGES)

    def sign(self, msg: Any, kind: MessageKind, stamp_s: float) -> Any:
        """`msg` signed (in place) at its sim time `stamp_s`, or now in real time."""
        return self.trust.sign(msg, kind, stamp_s if self.lockstep else wall_time_s())

    def refused(
        self, msg: Any, kind: MessageKind, sender: str, stream: str, *, latched: bool = False
    ) -> bool:
        """Whether a received message on topic `stream` fails its checks (counted by reason in
        `counts`; a warning every 5 s at most). The topic's rate limit is spent only on the
        signature check, once every cheap check has passed: a flood of messages an outsider
        signed with its own key (or none) never starves the genuine ones."""
        clock_s = self.clock_s if self.lockstep else time.monotonic()
        if not self.lockstep:
            now_s = wall_time_s()
        elif sender in (WORLD, COORDINATOR):
            stamp = msg.header.stamp
            now_s = max(self.clock_s, stamp.sec + stamp.nanosec * 1e-9)
        else:
            now_s = self.clock_s + 2 * self.step_s
        why = self.trust.check(
            msg,
            kind,
            sender,
            now_s,
            latched=latched,
            budget=lambda: self.limit.allows(stream, clock_s),
        )
        if why is None:
            return False
        self.node.get_logger().warning(
            f"refused a {kind.name.lower()} claiming {sender}: {why}", throttle_duration_sec=5.0
        )
        return True

    def counts(self) -> dict[str, int]:
        """Refusals by reason (`platoon.security.Rejection`), the non-zero ones."""
        return self.trust.counts()
