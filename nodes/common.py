"""What every node shares: the run mode, loading the model, start-up and shutdown in the manner
of ros2/demos, and waiting on conditions while spinning."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterable
from enum import StrEnum

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from platoon.corridor_scenario import load_any
from platoon.multilane import CorridorConfig
from platoon.scenario import ScenarioError
from platoon.sim import SimConfig

#: Default time to wait for a node that should answer (a CAV's beacon, the coordinator's step).
DEFAULT_TIMEOUT_S = 10.0


class Mode(StrEnum):
    """How the nodes keep time."""

    LOCKSTEP = "lockstep"  #: step k + 1 only once every live CAV has reported step k (default)
    REALTIME = "realtime"  #: every node on wall-clock timers, as on a hardware-in-the-loop rig


def ensure_loopback() -> None:
    """Keep DDS discovery on this host unless the user chose otherwise (an explicit opt-in)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def load_config(path: str) -> SimConfig | CorridorConfig:
    """The scenario (single-lane or corridor), or exit 2 with one line naming the bad field."""
    try:
        return load_any(path)
    except ScenarioError as exc:
        fail(f"scenario {path}: {exc}")


def fail(message: str) -> None:
    """One line on stderr and exit code 2 (bad input), never a traceback."""
    print(f"platoon: error: {message}", file=sys.stderr, flush=True)
    raise SystemExit(2)


def describe(text: str, *, read_only: bool = False) -> ParameterDescriptor:
    """A parameter descriptor (every parameter of the nodes is declared with one)."""
    return ParameterDescriptor(description=text, read_only=read_only)


def spin_until(
    executor: SingleThreadedExecutor, done: Callable[[], bool], timeout_s: float
) -> bool:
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


def run_nodes(
    nodes: Iterable[Node], main: Callable[[SingleThreadedExecutor], int] | None = None
) -> int:
    """Spin nodes on one executor until done or Ctrl-C; destroy them and shut down cleanly.

    `main`, if given, drives the executor itself (the world's step loop) and returns the exit code.
    """
    executor = SingleThreadedExecutor()
    nodes = list(nodes)
    for node in nodes:
        executor.add_node(node)
    code = 0
    try:
        if main is not None:
            code = main(executor)
        else:
            executor.spin()
        flush_publishers(nodes)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    except Exception:
        if rclpy.ok():
            raise
        code = 130  # a signal shut the context down while a callback was being set up
    finally:
        for node in nodes:
            node.destroy_node()
        executor.shutdown(timeout_sec=0.5)
        rclpy.try_shutdown()
    return code
