"""`platoon keys`: the key directory it writes (keys mode 0600, every principal loadable), whole
or not at all, and every bad argument one line with exit code 2, nothing written."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from platoon.security import COORDINATOR, WORLD, load_identity, load_trust, vehicle_principal
from platoon.security.keys import check_issued
from tools.cli import main

ROOT = Path(__file__).resolve().parent.parent
HIL = str(ROOT / "scenarios" / "hil.yaml")


def _only_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.startswith("platoon: error: ") and err.count("\n") == 1, err
    return err


def test_keys_writes_a_directory_of_keys_and_certificates(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "keys"
    assert main(["keys", "--out", str(out), "--vehicles", "1-3,7"]) == 0
    assert capsys.readouterr().out == (
        f"{out}: authority.pem and keys for 4 vehicles, coordinator, world\n"
    )
    names = [*(vehicle_principal(i) for i in (1, 2, 3, 7)), COORDINATOR, WORLD]
    authority = load_trust(out)
    for name in names:
        assert (out / f"{name}.key.pem").stat().st_mode & 0o777 == 0o600
        assert (out / f"{name}.cert.pem").stat().st_mode & 0o777 == 0o644
        assert check_issued(load_identity(out, name).certificate, authority) == name
    assert len(list(out.iterdir())) == 1 + 2 * len(names)
    assert [p.name for p in tmp_path.iterdir()] == ["keys"]  # no staging left behind


def test_keys_for_every_cav_a_scenario_plans(tmp_path: Path) -> None:
    from platoon.engine import planned_cav_ids
    from platoon.scenario import load

    ids = planned_cav_ids(load(HIL))
    assert main(["keys", "--out", str(tmp_path / "k"), "--scenario", HIL]) == 0
    cavs = sorted(p.name for p in (tmp_path / "k").glob("vehicle-*.key.pem"))
    assert cavs == sorted(f"{vehicle_principal(i)}.key.pem" for i in ids) and ids


def test_a_non_empty_directory_is_kept_unless_force(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "k")
    assert main(["keys", "--out", out, "--vehicles", "1"]) == 0
    before = (tmp_path / "k" / "authority.pem").read_bytes()
    assert main(["keys", "--out", out, "--vehicles", "2"]) == 2
    assert "exists and is not empty (--force replaces it)" in _only_line(capsys)
    assert (tmp_path / "k" / "authority.pem").read_bytes() == before
    assert main(["keys", "--out", out, "--vehicles", "2", "--force"]) == 0
    assert (tmp_path / "k" / "authority.pem").read_bytes() != before
    assert sorted(p.name for p in (tmp_path / "k").glob("vehicle-*")) == [
        "vehicle-2.cert.pem",
        "vehicle-2.key.pem",
    ]
    assert [p.name for p in tmp_path.iterdir()] == ["k"]


def test_a_failure_half_way_leaves_nothing_that_looks_good(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import platoon.security.keys as keys

    real = keys._write
    written: list[Path] = []

    def write_then_fail(path: Path, data: bytes, mode: int) -> None:
        if len(written) == 5:
            raise OSError(28, "No space left on device")
        written.append(path)
        real(path, data, mode)

    monkeypatch.setattr(keys, "_write", write_then_fail)
    assert main(["keys", "--out", str(tmp_path / "k"), "--vehicles", "1-5"]) == 2
    assert "cannot write (No space left on device)" in _only_line(capsys)
    assert list(tmp_path.iterdir()) == []


def _cases(tmp: Path) -> list[tuple[list[str], str]]:
    (tmp / "a_file").write_text("x")
    out = ["--out", str(tmp / "k")]
    return [
        ([*out, "--vehicles", "0-3"], "argument --vehicles: must be vehicle ids 1..4294967295"),
        ([*out, "--vehicles", "3-1"], "got '3-1'"),
        ([*out, "--vehicles", "x"], "argument --vehicles"),
        ([*out, "--vehicles", "1,,2"], "argument --vehicles"),
        ([*out, "--vehicles", "99999999999"], "argument --vehicles"),
        ([*out, "--vehicles", "1-100000"], "at most 10000 vehicles"),
        ([*out, "--vehicles", "1", "--scenario", HIL], "not allowed with argument --vehicles"),
        (out, "one of the arguments --vehicles --scenario is required"),
        (["--vehicles", "1"], "the following arguments are required: --out"),
        ([*out, "--scenario", str(tmp / "missing.yaml")], "missing.yaml: cannot read"),
        ([*out, "--vehicles", "1", "--validity-s", "nan"], "argument --validity-s"),
        ([*out, "--vehicles", "1", "--validity-s", "0"], "argument --validity-s"),
        (["--out", str(tmp / "a_file"), "--vehicles", "1"], "not a directory"),
        (["--out", str(tmp / "no" / "such"), "--vehicles", "1"], "does not exist"),
        ([*out, "--vehicles", "1", "--bogus"], "unrecognized arguments: --bogus"),
    ]


def test_bad_arguments_are_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for argv, needle in _cases(tmp_path):
        assert main(["keys", *argv]) == 2, argv
        assert needle in _only_line(capsys), argv
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]  # nothing written


def test_the_command_line_exit_code_and_no_traceback(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "tools.cli",
            "keys",
            "--out",
            str(tmp_path / "k"),
            "--vehicles",
            "0",
        ],  # fmt: skip
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "argument --vehicles" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "k").exists()
