"""Benchmark: where a one-CAV process's memory goes, import by import.

Run: ./dev exec python bench/node_memory.py
Prints the resident memory (VmRSS) of a fresh interpreter after each stage of what
`platoon cav` loads: numpy, rclpy, the message types, cryptography (OpenSSL, for signing), the
project's core and nodes, then an rclpy context with one node on a loopback domain (Fast DDS's
participant). The stages run in one process in this order, so each figure is what that stage
adds on top of the previous ones.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys

STAGES = (
    ("numpy", "numpy"),
    ("rclpy (client library, rcl, rmw)", "rclpy,rclpy.executors,rclpy.node"),
    ("message types (platoon_msgs)", "platoon_msgs.msg"),
    (
        "cryptography (OpenSSL: signing, certificates)",
        "cryptography.hazmat.primitives.asymmetric.ec,cryptography.x509",
    ),
    ("the core (platoon: engine, agents, security)", "platoon.engine,platoon.agents.cav"),
    ("the nodes (nodes.cav, tools.cli, trust)", "platoon_msgs_py.trust,nodes.cav"),
)


def rss_mb() -> float:
    """This process's resident memory, MB."""
    with open("/proc/self/status", encoding="ascii") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def stages() -> None:
    """Run in a fresh interpreter: print each stage's figure."""
    last = rss_mb()
    print(f"{'interpreter':48} {last:6.1f} MB")
    for label, modules in STAGES:
        for name in modules.split(","):
            importlib.import_module(name)
        now = rss_mb()
        print(f"{label:48} {now - last:+6.1f} MB  -> {now:6.1f} MB")
        last = now
    import rclpy
    from rclpy.node import Node

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    node = Node("memory_probe", context=context)
    now = rss_mb()
    label = "a context and one node (Fast DDS participant)"
    print(f"{label:48} {now - last:+6.1f} MB  -> {now:6.1f} MB")
    node.destroy_node()
    rclpy.shutdown(context=context)


def main() -> None:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    env.setdefault("ROS_DOMAIN_ID", "42")
    subprocess.run([sys.executable, __file__, "--stages"], env=env, check=True)


if __name__ == "__main__":
    if sys.argv[1:] == ["--stages"]:
        stages()
    else:
        main()
