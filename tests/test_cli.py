"""The `platoon` command line: --help everywhere, and every bad argument one line with exit
code 2 before anything starts (issue 13), including a fuzz test of the argument parsers."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from platoon.errors import RecordingError, RunFailedError, ScenarioError, UsageError
from tools.cli import NODE_COMMANDS, main, usage_errors

ROOT = Path(__file__).resolve().parent.parent
SHORT = str(ROOT / "scenarios" / "short.yaml")


@pytest.mark.parametrize("command", ["run", *(c for c in NODE_COMMANDS if c != "repair")])
def test_help(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--help"])
    assert exit_info.value.code == 0
    assert "usage:" in capsys.readouterr().out


def test_repair_usage_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["repair"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_one_place_turns_errors_into_exit_codes(capsys: pytest.CaptureFixture[str]) -> None:
    def raising(exc: Exception) -> int:
        raise exc

    wrapped = usage_errors(raising)
    for exc in (UsageError("x"), ScenarioError("a.b", "bad"), RecordingError("r: not found")):
        assert wrapped(exc) == 2
        assert capsys.readouterr().err == f"platoon: error: {exc}\n"
    assert wrapped(RunFailedError("the world failed\n(exit 1)")) == 1
    assert capsys.readouterr().err == "platoon: run failed: the world failed (exit 1)\n"


@pytest.fixture
def no_run(monkeypatch: pytest.MonkeyPatch) -> type[Exception]:
    """`platoon run` stops where the run would start (raising `StartedError`)."""
    import tools.run

    class StartedError(Exception):
        pass

    def execute(request: object) -> Any:
        raise StartedError

    monkeypatch.setattr(tools.run, "execute", execute)
    return StartedError


def _run_cases(tmp: Path) -> list[tuple[list[str], str]]:
    (tmp / "a_file").write_text("x")
    out = ["--out", str(tmp / "runs")]
    return [
        (["run", SHORT, "--out", str(tmp / "a_file")], "--out " + str(tmp / "a_file")),
        (["run", SHORT, "--out", str(tmp / "no" / "such")], "does not exist"),
        (["run", SHORT, *out, "--timeout-s", "inf"], "argument --timeout-s: must be a duration"),
        (["run", SHORT, *out, "--timeout-s", "1e-9"], "of 0.1 to 3600 s, got '1e-9'"),
        (["run", SHORT, *out, "--timeout-s", "nan"], "argument --timeout-s"),
        (["run", SHORT, *out, "--v2v-delay-s", "-1"], "must be a duration of 0 to 10 s, got '-1'"),
        (["run", SHORT, *out, "--v2v-loss", "2"], "--v2v-loss: must be a probability of 0 to 1"),
        (["run", SHORT, *out, "--v2v-loss", "nan"], "of 0 to 1, got 'nan'"),
        (["run", SHORT, *out, "--v2v-rate-hz", "0.5"], "--v2v-rate-hz: must be a rate of 1 to"),
        (["run", SHORT, *out, "--v2v-rate-hz", "11"], "of 1 to 10 Hz, got '11'"),
        (["run", SHORT, *out, "--mode", "embedded", "--timeout-s", "3"], "--timeout-s: not for"),
        (["run", SHORT, *out, "--mode", "embedded", "--cavs-per-process", "2"], "not for"),
        (["run", SHORT, *out, "--cavs-per-process", "0"], "must be a whole number 1..10000"),
        (["run", SHORT, *out, "--duration-s", "nan"], "duration_s: must be finite, got nan"),
        (["run", SHORT, *out, "--duration-s", "-3"], "duration_s: must be > 0"),
        (["run", SHORT, *out, "--seed", "x"], "argument --seed: invalid int value: 'x'"),
        (["run"], "the following arguments are required: scenario"),
        (["run", SHORT, "--mode", "fast"], "argument --mode: invalid choice: 'fast'"),
        (["run", SHORT, "--bogus"], "unrecognized arguments: --bogus"),
        ([], "the following arguments are required: command"),
        (["launch"], "argument command: invalid choice: 'launch'"),
    ]


def test_run_arguments_are_checked_before_anything_starts(
    tmp_path: Path, no_run: type[Exception], capsys: pytest.CaptureFixture[str]
) -> None:
    for argv, needle in _run_cases(tmp_path):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("platoon: error: ") and err.count("\n") == 1, (argv, err)
        assert needle in err, (argv, err)
    assert not (tmp_path / "runs").exists() and not (tmp_path / "no").exists()
    with pytest.raises(no_run):  # and the good ones reach the run
        main(["run", SHORT, "--out", str(tmp_path / "runs"), "--mode", "realtime",
              "--v2v-delay-s", "0.1", "--timeout-s", "3", "--cavs-per-process", "2"])  # fmt: skip
    for mode in ("lockstep", "embedded", "realtime"):  # V2V in every mode (issue 9)
        with pytest.raises(no_run):
            main(["run", SHORT, "--out", str(tmp_path / "runs"), "--mode", mode,
                  "--v2v-delay-s", "0.1", "--v2v-loss", "0.5", "--v2v-rate-hz", "5"])  # fmt: skip


def test_v2v_options_set_the_scenario_channel(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """--v2v-delay-s / --v2v-loss / --v2v-rate-hz override channel.latency_s / loss / rate_hz,
    keeping the scenario's other channel keys; without them the channel is the scenario's."""
    import tools.run

    requests: list[Any] = []
    monkeypatch.setattr(tools.run, "execute", lambda request: requests.append(request) or 1 / 0)
    doc = yaml.safe_load(Path(SHORT).read_text())
    doc["channel"] = {"loss": 0.1, "jitter_s": 0.02}
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(doc))
    out = ["--out", str(tmp_path)]
    with pytest.raises(ZeroDivisionError):  # the run would start here
        main(["run", str(scenario), *out, "--v2v-delay-s", "0.2", "--v2v-loss", "0.5"])
    with pytest.raises(ZeroDivisionError):
        main(["run", str(scenario), *out, "--mode", "embedded", "--v2v-rate-hz", "2"])
    with pytest.raises(ZeroDivisionError):
        main(["run", str(scenario), *out])
    first, second, third = (r.document["channel"] for r in requests)
    assert first == {"loss": 0.5, "jitter_s": 0.02, "latency_s": 0.2}
    assert second == {"loss": 0.1, "jitter_s": 0.02, "rate_hz": 2.0}
    assert third == {"loss": 0.1, "jitter_s": 0.02}
    from platoon.scenario import parse

    channel = parse(requests[0].document).v2x.channel  # what the run is configured with
    assert (channel.latency_s, channel.loss, channel.jitter_s) == (0.2, 0.5, 0.02)


def test_an_embedded_run_with_a_lossy_channel(tmp_path: Path) -> None:
    """The run directory's scenario.yaml carries the overridden channel, and summary.json the
    radio's books (`v2v`) and the link-mode changes (`degradations`)."""
    from runtime_helpers import platoon, run_dir_of

    proc = platoon(["run", SHORT, "--mode", "embedded", "--v2v-loss", "0.5", "--v2v-rate-hz",
                    "5", "--no-render", "--out", str(tmp_path)], timeout_s=120)  # fmt: skip
    run_dir = run_dir_of(proc.stdout)
    assert run_dir.parent == tmp_path
    channel = yaml.safe_load((run_dir / "scenario.yaml").read_text())["channel"]
    assert channel["loss"] == 0.5 and channel["rate_hz"] == 5
    summary = json.loads((run_dir / "summary.json").read_text())
    v2v = summary["v2v"]
    assert {"sent", "delivered", "dropped", "age_at_use_s"} <= set(v2v), v2v
    assert v2v["sent"] == v2v["delivered"] + v2v["dropped"] and v2v["dropped"] > 0, v2v
    assert isinstance(summary["degradations"], dict), summary["degradations"]


def test_a_shortened_run_leaves_out_the_incidents_after_its_end(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import tools.run

    requests: list[Any] = []
    monkeypatch.setattr(tools.run, "execute", lambda request: requests.append(request) or 1 / 0)
    with pytest.raises(ZeroDivisionError):  # the run would start here
        main(["run", SHORT, "--duration-s", "15", "--out", str(tmp_path)])
    (request,) = requests
    assert request.document["duration_s"] == 15 and request.document["incidents"] == []
    assert "leaves out incidents[0] (it starts at 30 s)" in capsys.readouterr().err


NODE_CASES = [
    (["cav", "--scenario", SHORT, "--id", "-5"], "argument --id: must be a vehicle id 1.."),
    (["cav", "--scenario", SHORT, "--id", "99999999999"], "got '99999999999'"),
    (["cav", "--scenario", SHORT, "--id", "0"], "must be a vehicle id 1..4294967295"),
    (["cav", "--scenario", SHORT, "--id", "3", "3"], "a vehicle id is given twice"),
    (["cav", "--scenario", SHORT, "--id", "x"], "argument --id"),
    (["cav", "--scenario", "missing.yaml", "--id", "3"], "scenario missing.yaml: cannot read"),
    (["world", "--scenario", SHORT, "--timeout-s", "inf"], "argument --timeout-s"),
    (["world", "--scenario", SHORT, "--startup-timeout-s", "0"], "--startup-timeout-s"),
    (["world", "--scenario", SHORT, "--summary", "/no/such/dir/s.json"], "--summary"),
    (["world"], "the following arguments are required: --scenario"),
    (["coordinator", "--scenario"], "argument --scenario: expected one argument"),
    (["record", "--out", "x", "--flush-s", "inf"], "argument --flush-s"),
    (["render"], "the following arguments are required: RUN_DIR"),
    (["render", "/no/such/run"], "/no/such/run: not found"),
    (["replay", "/no/such/run"], "/no/such/run"),
]


@pytest.mark.ros
@pytest.mark.parametrize(("argv", "needle"), NODE_CASES, ids=[" ".join(c[0]) for c in NODE_CASES])
def test_node_arguments_are_one_line(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("rclpy")
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("platoon: error: ") and err.count("\n") == 1, err
    assert needle in err, err


@pytest.mark.ros
def test_a_negative_time_gap_is_refused_by_the_cav_node(tmp_path: Path) -> None:
    """`-p time_gap_s:=-1.0`: the descriptor's range refuses it; one line, exit 2."""
    from ros_helpers import new_domain_id, require_ros, ros_env

    require_ros()
    cases = [
        ("time_gap_s:=-1.0", "parameter time_gap_s: must be >= 0.1 and <= 5, got -1.0"),
        ("time_gap_s:=0.05", "parameter time_gap_s: must be >= 0.1 and <= 5, got 0.05"),
        ("gain_per_s:=0.0", "parameter gain_per_s: must be > 0 and <= 10, got 0.0"),
        ("mass_kg:=nan", "parameter mass_kg: must be >= 100"),
        ("time_gap_s:=1", "must be a number with a point (1.0, not 1)"),
    ]
    with ros_env(new_domain_id()) as env:
        for override, needle in cases:
            proc = subprocess.run(
                [sys.executable, "-m", "tools.cli", "cav", "--scenario", SHORT, "--id", "1",
                 "--ros-args", "-p", override],  # fmt: skip
                capture_output=True, text=True, cwd=ROOT, env=env, timeout=60,
            )  # fmt: skip
            assert proc.returncode == 2, (override, proc.stderr)
            assert proc.stderr.count("\n") == 1 and needle in proc.stderr, (override, proc.stderr)


@pytest.mark.ros
def test_cav_parameters_cannot_change_after_start_up() -> None:
    from ros_helpers import new_domain_id, require_ros

    require_ros()
    from dataclasses import replace

    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from nodes.cav import CavNode
    from nodes.common import Mode
    from platoon.scenario import load

    ctx = Context()
    rclpy.init(context=ctx, domain_id=new_domain_id())
    try:
        node = CavNode(7, load(SHORT).model, Mode.LOCKSTEP, context=ctx)
        descriptor = node.describe_parameter("time_gap_s")
        assert (descriptor.floating_point_range[0].from_value,
                descriptor.floating_point_range[0].to_value) == (0.1, 5.0)  # fmt: skip
        (result,) = node.set_parameters([Parameter("time_gap_s", value=0.8)])
        assert not result.successful and "start-up only" in result.reason
        assert node.get_parameter("time_gap_s").value == 0.6
        with pytest.raises(UsageError, match="cav 8: parameter time_gap_s: must be >= 0.1"):
            CavNode(8, load(SHORT).model, Mode.LOCKSTEP, context=ctx,
                    parameter_overrides=[Parameter("time_gap_s", value=-1.0)])  # fmt: skip
        coarse = replace(load(SHORT).model, step_s=0.5)  # the scenario's step bounds h_des
        with pytest.raises(UsageError, match=r"must be at least step_s = 0.5 s .*got 0.3"):
            CavNode(9, coarse, Mode.LOCKSTEP, context=ctx,
                    parameter_overrides=[Parameter("time_gap_s", value=0.3)])  # fmt: skip
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


# ---- fuzz -----------------------------------------------------------------------------------
TOKENS = st.sampled_from([
    "--mode", "lockstep", "realtime", "embedded", "--seed", "--duration-s", "--out",
    "--cavs-per-process", "--timeout-s", "--v2v-delay-s", "--v2v-loss", "--v2v-rate-hz",
    "--no-render", "--force", "-1", "0", "0.5", "1", "2", "3", "11", "1e-9", "inf", "nan",
    "-inf", "1e308", "99999999999", "x", "", "--", "-", "=",
    "--mode=embedded", "--timeout-s=inf", "--seed=2", "s.yaml", "missing.yaml", "runs",
    "a_file", "a_file/x", "no/such/dir",
])  # fmt: skip
ARGV = st.lists(TOKENS | st.text(max_size=12), max_size=8)


@settings(
    max_examples=300,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(argv=ARGV)
def test_fuzz_run_arguments(
    argv: list[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    no_run: type[Exception],
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Any `platoon run` command line reaches the run or gets one line and exit 2."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.yaml").write_text(Path(SHORT).read_text())
    (tmp_path / "a_file").write_text("x")
    try:
        code = main(["run", *argv])
    except no_run:
        return
    except SystemExit as exc:  # --help
        assert exc.code == 0
        return
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("platoon: error: ") and err.count("\n") == 1, err


NODE_TOKENS = st.sampled_from([
    "--scenario", "s.yaml", "missing.yaml", "--id", "1", "7", "-5", "0", "99999999999", "x",
    "--mode", "lockstep", "realtime", "--exit-when-done", "--timeout-s", "--startup-timeout-s",
    "inf", "nan", "1e-9", "2", "--summary", "out.json", "no/such/dir/out.json", "--recorded",
    "--ros-args", "-p", "time_gap_s:=-1.0", "--",
])  # fmt: skip


@pytest.mark.ros
@settings(
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    command=st.sampled_from(["cav", "world", "coordinator"]),
    argv=st.lists(NODE_TOKENS | st.text(max_size=8), max_size=8),
)
def test_fuzz_node_arguments(
    command: str,
    argv: list[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Any node command line reaches `rclpy.init` (stopped there) or gets one line and exit 2."""
    rclpy = pytest.importorskip("rclpy")

    class StartedError(Exception):
        pass

    def init(*args: object, **kwargs: object) -> None:
        raise StartedError

    monkeypatch.setattr(rclpy, "init", init)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.yaml").write_text(Path(SHORT).read_text())
    try:
        code = main([command, *argv])
    except StartedError:
        return
    except SystemExit as exc:  # --help
        assert exc.code == 0
        return
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("platoon: error: ") and err.count("\n") == 1, err


def test_a_run_beyond_what_loopback_discovery_serves_gets_the_discovery_server() -> None:
    """rmw_fastrtps pings participant ids 0-31 on loopback: a larger run needs the server
    (unless told otherwise), a smaller one keeps simple discovery (unless asked)."""
    from tools.discovery import LOCALHOST_PEER_IDS, SIMPLE_DISCOVERY_MAX_PROCESSES, needs_server

    assert SIMPLE_DISCOVERY_MAX_PROCESSES < LOCALHOST_PEER_IDS
    assert not needs_server(SIMPLE_DISCOVERY_MAX_PROCESSES, None)
    assert needs_server(SIMPLE_DISCOVERY_MAX_PROCESSES + 1, None)
    assert not needs_server(200, False) and needs_server(3, True)
