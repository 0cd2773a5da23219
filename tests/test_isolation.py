"""Run isolation (tools/isolation.py): one ROS domain per run, and two runs forced onto one domain
fail loudly instead of mixing their messages."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from runtime_helpers import ROOT, ros_env

from platoon.errors import RunFailedError
from tools.isolation import (
    AUTO_MARKER,
    RUNTIME_DIR_VAR,
    claim_domain,
    domains_spanned,
    foreign_nodes,
)

SHORT = "scenarios/short.yaml"


def test_a_claimed_domain_is_exclusive_while_any_process_of_the_run_holds_it(
    tmp_path: Path,
) -> None:
    env = {RUNTIME_DIR_VAR: str(tmp_path), "ROS_DOMAIN_ID": "7", AUTO_MARKER: "7"}
    with claim_domain(env) as first, claim_domain(env) as second:  # ./dev's 7 is a hint
        assert first.domain_id == 7 and second.domain_id == 8
    forced = {RUNTIME_DIR_VAR: str(tmp_path), "ROS_DOMAIN_ID": "42"}
    claim = claim_domain(forced)
    child = subprocess.Popen(["sleep", "30"], pass_fds=tuple(claim.fds))  # a node of the run
    try:
        claim.release()
        with pytest.raises(RunFailedError, match=r"ROS_DOMAIN_ID=42 is in use by another"):
            claim_domain(forced)
    finally:
        child.kill()
        child.wait()
    claim_domain(forced).release()  # the last holder gone: free again


def test_a_run_whose_ports_reach_the_next_domain_claims_that_domain_too(tmp_path: Path) -> None:
    # DDS-RTPS 9.6.1.1: participant i of domain d listens at 7400 + 250 d + 11 + 2 i (user
    # unicast, the highest of its ports), so n participants reach that many domains' ranges:
    for n in (1, 119, 120, 121, 200, 245, 246, 500):
        assert domains_spanned(n) == 1 + (11 + 2 * (n - 1)) // 250, n
    env = {RUNTIME_DIR_VAR: str(tmp_path), "ROS_DOMAIN_ID": "7", AUTO_MARKER: "7"}
    with claim_domain(env, participants=200) as big:
        assert big.domain_id == 7 and len(big.fds) == 2
        with claim_domain({**env, "ROS_DOMAIN_ID": "8", AUTO_MARKER: "8"}) as after:
            assert after.domain_id == 9  # 8 carries the big run's ports
        with pytest.raises(RunFailedError, match=r"ROS_DOMAIN_ID=6 \(\.\.7: its ports\) is in"):
            claim_domain({RUNTIME_DIR_VAR: str(tmp_path), "ROS_DOMAIN_ID": "6"}, participants=130)
    with claim_domain({**env, "ROS_DOMAIN_ID": "100", AUTO_MARKER: "100"}, 200) as last:
        assert last.domain_id + 1 <= 100  # never beyond the automatic range


def test_foreign_nodes_are_a_second_world_coordinator_or_recorder_or_another_run_s_cav() -> None:
    own = [
        ("world", "/"),
        ("coordinator", "/"),
        ("platoon_recorder", "/"),
        ("cav_3", "/vehicle_3"),
    ]
    assert foreign_nodes([*own, ("_ros2cli_123", "/"), ("platoon_replay", "/")], {3}) == []
    assert foreign_nodes([*own, *own, ("cav_9", "/vehicle_9")], {3}) == [
        "2 world nodes",
        "2 coordinator nodes",
        "2 platoon_recorder nodes",
        "2 /vehicle_3/cav_3 nodes",
        "/vehicle_9/cav_9 (not a CAV of this run)",
    ]


def _start_run(out: Path, env: dict[str, str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "run", SHORT, "--out", str(out), "--no-render"],
        cwd=ROOT,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _world_waiting(out: Path, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for log in out.glob(".*.partial/logs/world.log"):
            if "waiting up to" in log.read_text(errors="replace"):
                return
        time.sleep(0.2)
    pytest.fail(f"no world started in {out}")


def _failed_line(run: subprocess.Popen[str], timeout_s: float = 60.0) -> str:
    _, err = run.communicate(timeout=timeout_s)
    assert run.returncode == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("platoon: run failed: "), err
    return lines[0]


@pytest.mark.ros
def test_two_runs_forced_onto_one_domain_fail_loudly(tmp_path: Path) -> None:
    env = ros_env()  # a ROS_DOMAIN_ID of the user's: forced, not claimed freely
    env[RUNTIME_DIR_VAR] = str(tmp_path / "host")
    # a, and c, which the lock cannot see (its locks elsewhere, as on another host or container)
    runs = [
        _start_run(tmp_path / "a", env),
        _start_run(tmp_path / "c", {**env, RUNTIME_DIR_VAR: str(tmp_path / "elsewhere")}),
    ]
    try:
        _world_waiting(tmp_path / "a")
        # b, on this host: refused before anything starts
        line = _failed_line(_start_run(tmp_path / "b", env), 30.0)
        assert f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} is in use by another platoon run" in line
        assert not (tmp_path / "b").exists() or not list((tmp_path / "b").iterdir())
        # a and c: each world sees the other's nodes (whichever are up), and stops saying so
        seen = rf"another run is on ROS domain {env['ROS_DOMAIN_ID']}: 2 (world|coordinator|"
        for run in runs:
            assert re.search(seen + "platoon_recorder) nodes", _failed_line(run))
    finally:
        for run in runs:
            if run.poll() is None:
                run.kill()
                run.communicate()
    for out in (tmp_path / "a", tmp_path / "c"):
        assert not list(out.glob("[!.]*")), "a failed run must not look like a result"
