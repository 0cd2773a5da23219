"""Running `platoon` as a user would (a subprocess on its own loopback DDS domain) and reading
its recordings back with rosbags, a reader independent of ours."""

from __future__ import annotations

import itertools
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader

from platoon_msgs_py import decode

ROOT = Path(__file__).resolve().parent.parent
_domains = itertools.count()


def ros_env() -> dict[str, str]:
    """This process's environment with loopback discovery and a domain of its own."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["ROS_DOMAIN_ID"] = str(110 + (os.getpid() * 7 + next(_domains)) % 110)
    return env


def platoon(
    args: list[str],
    *,
    timeout_s: float = 300.0,
    env: dict[str, str] | None = None,
    check: bool = True,
) -> subprocess.CompletedProcess[str]:
    """`platoon ARGS` in a subprocess."""
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", *args],
        cwd=ROOT,
        env=env or ros_env(),
        capture_output=True,
        text=True,
        timeout=timeout_s,
        stdin=subprocess.DEVNULL,
    )
    if check and proc.returncode != 0:
        raise AssertionError(
            f"platoon {' '.join(args)} -> {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
        )
    return proc


def run_dir_of(output: str) -> Path:
    """The run directory a `platoon run` printed."""
    match = re.search(r"^recording: (.+)$", output, re.M)
    assert match, output
    return Path(match.group(1))


def canonical(raw: bytes, msgtype: str) -> bytes:
    """The message's CDR with zero alignment padding: the bytes every writer agrees on.

    CDR leaves the content of padding bytes open, and rclpy's serializer does not always zero
    them (seen after int8 sequences), so byte-for-byte comparisons use these bytes. A
    signature is reset to unsigned: each run has keys of its own, and the embedded engine signs
    nothing (`signed_bytes` keeps it).
    """
    message = decode.deserialize(raw, msgtype)
    if hasattr(message, "signature"):
        message.signature = decode.unsigned()
    return decode.serialize(message, msgtype)


def signed_bytes(raw: bytes, msgtype: str) -> bytes:
    """`canonical`, signature kept (two runs with the same keys sign the same bytes)."""
    return decode.serialize(decode.deserialize(raw, msgtype), msgtype)


def messages(
    run_dir: Path, topic_prefix: str = "", *, signed: bool = False
) -> Iterator[tuple[str, int, Any, bytes]]:
    """(topic, log time ns, decoded message, canonical CDR bytes) of a recording, in log-time
    order; `signed`: the bytes with their signatures (`signed_bytes`)."""
    as_bytes = signed_bytes if signed else canonical
    store = decode.typestore()
    with AnyReader([run_dir], default_typestore=store) as reader:
        connections = [c for c in reader.connections if c.topic.startswith(topic_prefix)]
        for connection, timestamp, raw in reader.messages(connections=connections):
            message = reader.deserialize(raw, connection.msgtype)
            yield connection.topic, timestamp, message, as_bytes(raw, connection.msgtype)
