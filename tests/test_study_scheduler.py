"""Studies on a Dask distributed cluster (`--scheduler`): the same runs as the local pool, the
same progress bar, and one-line refusals (unreachable scheduler, a worker on other code).

The cluster is a `LocalCluster` on loopback only (no dashboard): nothing leaves 127.0.0.1.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import distributed
import pytest

from platoon.errors import UsageError
from platoon.scenario import load
from studies import runner
from studies.cases import DRAG_BOTH, QUICK_SCENARIO
from studies.runner import configuration_study

ROOT = Path(__file__).resolve().parent.parent
BASE = replace(load(QUICK_SCENARIO), demand_until_s=60.0, duration_s=240.0)  # as test_experiments
SEEDS, CONFIGURATIONS = (1, 2), ("none", "E")


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    """The address of a two-worker, one-thread-each cluster on 127.0.0.1."""
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        yield str(cluster.scheduler_address)


def test_a_study_on_a_cluster_equals_the_local_run(
    scheduler: str, capsys: pytest.CaptureFixture[str]
) -> None:
    local = configuration_study("short", SEEDS, DRAG_BOTH, CONFIGURATIONS, workers=2,
                                progress=False, base=BASE)  # fmt: skip
    remote = configuration_study("short", SEEDS, DRAG_BOTH, CONFIGURATIONS, base=BASE,
                                 scheduler=scheduler)  # fmt: skip
    assert remote.runs == local.runs  # every measure (RunResult compares all but wall_s)
    assert remote == local
    assert len(remote.runs) == 2 * 2 * 2  # cases x seeds x drag switches
    assert remote.workers == 2  # the cluster's worker threads
    assert "] 4/4 " in capsys.readouterr().err  # the same bar, one tick per simulation


def test_a_worker_on_other_code_is_refused(
    scheduler: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(runner, "_code_fingerprint", lambda: "not-the-workers")
    with pytest.raises(UsageError, match="runs other code or pins: code ") as caught:
        configuration_study("short", (1,), (False,), ("none",), base=BASE, progress=False,
                            scheduler=scheduler)  # fmt: skip
    assert "\n" not in str(caught.value)


def test_an_unreachable_scheduler_is_one_line_and_exit_2(tmp_path: Path) -> None:
    argv = ["study", "table3", "--quick", "--out", str(tmp_path / "out")]
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", *argv, "--scheduler", "tcp://127.0.0.1:1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith("platoon: error: scheduler tcp://127.0.0.1:1: "), proc.stderr
