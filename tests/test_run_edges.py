"""A run's edges as a user meets them: SIGTERM exits 143 (Ctrl-C 130) for the launcher and the
nodes, and a recorder that dies fails the run saying how to finish the recording."""

from __future__ import annotations

import glob
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from runtime_helpers import ROOT, ros_env

from platoon.errors import EXIT_INTERRUPTED, EXIT_TERMINATED
from platoon_msgs_py import decode
from platoon_msgs_py.channels import WORLD_STATE
from tools.runfile import RunReader

pytestmark = pytest.mark.ros

SHORT = "scenarios/short.yaml"


def _platoon(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("wb") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "tools.cli", *args],
            cwd=ROOT,
            env=ros_env(),
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
        )


def _until(cond: Callable[[], bool], what: str, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.1)


def _logged(pattern: Path, text: str) -> Callable[[], bool]:
    def found() -> bool:
        return any(text in Path(p).read_text(errors="replace") for p in glob.glob(str(pattern)))

    return found


def _catches_sigterm(pid: int) -> Callable[[], bool]:
    def caught() -> bool:
        status = Path(f"/proc/{pid}/status").read_text()
        mask = next(line for line in status.splitlines() if line.startswith("SigCgt:"))
        return bool(int(mask.split()[1], 16) & (1 << (signal.SIGTERM - 1)))

    return caught


def _stopped(proc: subprocess.Popen[bytes], sig: int) -> int:
    proc.send_signal(sig)
    try:
        return proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_sigterm_exits_143_and_ctrl_c_130(tmp_path: Path) -> None:
    from test_replay_render import make_replay_run

    for sig, code in ((signal.SIGTERM, EXIT_TERMINATED), (signal.SIGINT, EXIT_INTERRUPTED)):
        log = tmp_path / f"world_{sig}.log"
        world = _platoon(["world", "--scenario", SHORT], log)
        _until(_logged(log, "waiting up to"), "the world node")  # spinning, waiting for CAVs
        assert _stopped(world, sig) == code, log.read_text()
    make_replay_run(tmp_path / "rec")
    replay = _platoon(["replay", str(tmp_path / "rec"), "--rate", "0.01"], tmp_path / "replay.log")
    _until(_catches_sigterm(replay.pid), "replay's signal handlers")
    assert _stopped(replay, signal.SIGTERM) == EXIT_TERMINATED
    out = tmp_path / "runs"
    run = _platoon(["run", SHORT, "--out", str(out), "--no-render"], tmp_path / "run.log")
    _until(_logged(out / ".*.partial/logs/world.log", "waiting up to"), "the run's world")
    assert _stopped(run, signal.SIGTERM) == EXIT_TERMINATED
    assert "platoon: terminated; every node stopped" in (tmp_path / "run.log").read_text()
    assert not list(out.glob("[!.]*")), "an interrupted run must not look like a result"


def _child(parent: int, argument: str) -> int:
    """The pid of `parent`'s child process that has `argument` on its command line."""
    for pid in Path(f"/proc/{parent}/task/{parent}/children").read_text().split():
        if argument.encode() in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0"):
            return int(pid)
    raise AssertionError(f"no child of {parent} with {argument!r}")


def test_a_killed_recorder_fails_the_run_saying_how_to_repair(tmp_path: Path) -> None:
    out, log = tmp_path / "runs", tmp_path / "run.log"
    run = _platoon(["run", SHORT, "--out", str(out), "--no-render"], log)
    try:
        _until(lambda: any(p.stat().st_size > 50_000 for p in out.glob(".*/run.mcap")), "steps")
        recorder = _child(run.pid, "record")
        subprocess.run(["kill", "-KILL", str(recorder)], check=True)
        assert run.wait(timeout=60) == 1
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    (partial,) = out.glob(".*.partial")
    line = log.read_text().strip()
    assert line.startswith("platoon: run failed: the recorder failed (killed by SIGKILL)"), line
    assert line.endswith(f"`platoon repair {partial}` finishes it") and "\n" not in line, line
    repaired = subprocess.run(
        [sys.executable, "-m", "tools.cli", "repair", str(partial)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert repaired.returncode == 0, repaired.stderr
    reader = RunReader(partial)
    assert reader.finished
    steps = [
        int(decode.deserialize(message.data, WORLD_STATE.type_name).step)
        for _, message in reader.messages([WORLD_STATE.topic])
    ]
    assert len(steps) > 10 and steps == list(range(len(steps)))  # every step up to the last
