"""Running a study: every (case, seed) in a worker process, with a progress bar.

Each (case, seed) is one simulation, which books the fuel with and without the drag reduction,
in a worker process of a `ProcessPoolExecutor` (workers = os.cpu_count()). A run depends only on
its scenario, case and seed, and results are sorted by (drag switch, case, seed), so the outcome
does not depend on the number of workers or on the order in which runs finish.

With a `scheduler` address the same runs go to a Dask distributed cluster instead (`run_tasks`),
for studies one machine cannot finish in time; the default stays local.
"""

from __future__ import annotations

import gc
import hashlib
import math
import multiprocessing
import os
import platform
import sys
import time
import uuid
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np

import platoon
import studies
from platoon.engine import PAPER_CONFIGURATIONS, SimConfig, Simulation
from platoon.errors import UsageError
from platoon.metrics import moe
from platoon.scenario import load
from studies.cases import (
    CONFIGURATIONS,
    DRAG_BOTH,
    PENETRATIONS_PCT,
    SEEDS_TABLE3,
    SEEDS_TABLE4,
    STUDY_SCENARIO,
    Case,
    Task,
    task_config,
)
from studies.study import RunResult, Study

if TYPE_CHECKING:
    from distributed import Client

CONNECT_TIMEOUT_S = 10.0  #: how long to try to reach a scheduler, and to wait for a worker


def run_task(base: SimConfig, tasks: Sequence[Task]) -> list[RunResult]:
    """Run one (case, seed) of a study on the base scenario (in a worker process) and give a
    result per drag switch of `tasks` (all of that case and seed): the switch changes only the
    fuel booked, so one simulation books both (`fuel_l` off, `fuel_drag_on_l` on)."""
    started = time.perf_counter()
    result = Simulation(task_config(base, tasks[0])).run()
    wall_s = time.perf_counter() - started
    trips = result.trips
    everyone = moe(trips)["all"]
    n = int(trips.size)
    out = []
    for t in tasks:
        fuel = trips["fuel_drag_on_l"] if t.drag_reduction else trips["fuel_l"]
        out.append(
            RunResult(
                task=t,
                travel_time_s=float(everyone["travel_time_s"]) if n else math.nan,
                delay_s=float(everyone["delay_s"]) if n else math.nan,
                fuel_l=float(fuel.mean()) if n else math.nan,
                vehicles=n,
                cav_vehicles=int(moe(trips)["cav"]["vehicles"]),
                mean_distance_m=float(trips["distance_m"].mean()) if n else math.nan,
                mean_entry_wait_s=float(trips["entry_wait_s"].mean()) if n else math.nan,
                arrived=result.arrived,
                on_road_at_end=result.on_road_at_end,
                queued_at_end=result.queued_at_end,
                collisions=result.collisions,
                missed_exits=result.missed_exits,
                lane_changes=result.lane_changes,
                min_gap_m=result.min_gap_m,
                join_attempts=result.joins.attempts,
                joins=result.joins.joined,
                follower_share=result.joins.follower_share if result.joins.cav_s > 0 else 0.0,
                wall_s=wall_s,
            )
        )
    return out


class Progress:
    """A plain-text progress bar on a stream: `\\r[#####.....] 12/42  35 s`."""

    def __init__(self, total: int, stream: TextIO | None = None, width: int = 30) -> None:
        self.total, self.width = total, width
        self.stream = sys.stderr if stream is None else stream
        self.started = time.perf_counter()
        self.update(0)

    def update(self, done: int) -> None:
        """Redraw with `done` of `total` finished."""
        filled = self.width * done // max(self.total, 1)
        elapsed = time.perf_counter() - self.started
        bar = "#" * filled + "." * (self.width - filled)
        self.stream.write(f"\r[{bar}] {done}/{self.total}  {elapsed:.0f} s")
        self.stream.flush()

    def close(self) -> None:
        """End the bar's line."""
        self.stream.write("\n")
        self.stream.flush()


def run_tasks(
    base: SimConfig,
    tasks: Sequence[Task],
    workers: int | None = None,
    progress: bool = True,
    *,
    scheduler: str | None = None,
) -> tuple[RunResult, ...]:
    """Run every task in its own worker process; results sorted by `Task.key`.

    Workers are spawned (not forked), so a caller that holds threads or a ROS context is safe.
    With `scheduler` (a Dask scheduler's address, `workers` then None) they run on that cluster
    instead, whose workers must run this commit with this requirements.txt, or the results would
    differ (Python, numpy and the project's sources are checked: `_run_on_cluster`).
    """
    return _run(base, tasks, workers, progress, scheduler)[0]


def _groups(tasks: Sequence[Task]) -> list[list[Task]]:
    """The tasks by (case, seed): one simulation books every drag switch of a group."""
    runs: dict[tuple[int, int], list[Task]] = {}
    for t in tasks:
        runs.setdefault((t.case_index, t.seed), []).append(t)
    return list(runs.values())


def _run(
    base: SimConfig,
    tasks: Sequence[Task],
    workers: int | None,
    progress: bool,
    scheduler: str | None,
) -> tuple[tuple[RunResult, ...], int]:
    """`run_tasks`, and the number of workers that ran them (processes, or cluster threads)."""
    if scheduler is not None and workers is not None:
        raise ValueError("give workers (local processes) or scheduler (a cluster), not both")
    groups = _groups(tasks)
    if scheduler is not None:
        results, n_workers = _run_on_cluster(base, groups, scheduler, progress)
    else:
        results, n_workers = _run_locally(base, groups, workers, progress)
    return tuple(sorted(results, key=lambda r: r.task.key)), n_workers


def _run_locally(
    base: SimConfig, groups: list[list[Task]], workers: int | None, progress: bool
) -> tuple[list[RunResult], int]:
    """Each group in a spawned worker process of a `ProcessPoolExecutor`."""
    n_workers = max(1, min(workers or os.cpu_count() or 1, len(groups) or 1))
    bar = Progress(len(groups)) if progress else None
    results: list[RunResult] = []
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=n_workers, mp_context=context) as pool:
        futures = [pool.submit(run_task, base, group) for group in groups]
        for done, future in enumerate(as_completed(futures), start=1):
            results.extend(future.result())
            if bar is not None:
                bar.update(done)
    if bar is not None:
        bar.close()
    return results, n_workers


def _run_on_cluster(
    base: SimConfig, groups: list[list[Task]], scheduler: str, progress: bool
) -> tuple[list[RunResult], int]:
    """Each group as one task on the Dask cluster at `scheduler`; the cluster's thread count.

    The workers must run the same code with the same pins (this commit, this requirements.txt,
    the project importable, e.g. this repo's venv): otherwise the results differ. A worker whose
    Python, numpy or project sources differ from this process's is refused (`UsageError`), as
    are an unreachable or malformed address and a cluster without workers. CPU-bound runs hold
    the GIL: start workers with one thread each (`dask worker ADDRESS --nthreads 1`).
    """
    import distributed  # only here: a local study does not pay for the import

    client = _connect(scheduler)
    try:
        threads = _check_workers(client, scheduler)
        bar = Progress(len(groups)) if progress else None  # once the cluster is known good
        token = uuid.uuid4().hex  # distinct keys: nothing merged with another study's runs
        futures = [
            client.submit(run_task, base, group, key=f"platoon-run-{token}-{i}")
            for i, group in enumerate(groups)
        ]
        results: list[RunResult] = []
        finished = distributed.as_completed(  # type: ignore[no-untyped-call]
            futures, loop=client.loop
        )
        for done, future in enumerate(finished, start=1):
            results.extend(future.result())
            if bar is not None:
                bar.update(done)
        if bar is not None:
            bar.close()
    finally:
        client.close()  # type: ignore[no-untyped-call]
    return results, threads


def _connect(scheduler: str) -> Client:
    """A client of the scheduler at `scheduler` (`UsageError`, one line, if it cannot be)."""
    import distributed

    try:
        client: Client = distributed.Client(  # type: ignore[no-untyped-call]
            scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False
        )
        return client
    except (OSError, ValueError, TypeError) as exc:
        problem = _one_line(exc)
    # The half-made client is freed here, while its event loop runs: left to the exit, its
    # close would time out and print a traceback.
    gc.collect()
    raise UsageError(f"scheduler {scheduler}: {problem}")


def _check_workers(client: Client, scheduler: str) -> int:
    """The cluster's worker threads, once a worker is there and all run what this process runs."""
    try:
        client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
    except TimeoutError:
        raise UsageError(
            f"scheduler {scheduler}: no worker within {CONNECT_TIMEOUT_S:g} s"
        ) from None
    try:
        theirs = client.run(_environment)
    except Exception as exc:  # a worker without the project, or on older code
        raise UsageError(
            f"scheduler {scheduler}: a worker cannot run the project "
            f"({type(exc).__name__}: {_one_line(exc)})"
        ) from None
    mine = _environment()
    for address, env in sorted(theirs.items()):
        if env != mine:
            differ = ", ".join(f"{k} {env.get(k)} (here {v})" for k, v in mine.items()
                               if env.get(k) != v)  # fmt: skip
            raise UsageError(
                f"scheduler {scheduler}: worker {address} runs other code or pins: {differ}; "
                "run the workers from this commit with this requirements.txt"
            )
    return sum(client.nthreads().values())  # type: ignore[no-untyped-call]


def _one_line(exc: BaseException) -> str:
    """An exception's message on one line (its type when it has none)."""
    return " ".join(str(exc).split()) or type(exc).__name__


def _environment() -> dict[str, str]:
    """What a run's results depend on besides its inputs: Python, numpy and the project's code."""
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "code": _code_fingerprint(),
    }


def _code_fingerprint() -> str:
    """A hash of the simulator's and the studies' sources (`platoon`, `studies`)."""
    digest = hashlib.sha256()
    for package in (platoon, studies):
        root = Path(package.__file__ or "").parent
        for path in sorted(root.rglob("*.py")):
            digest.update(path.relative_to(root.parent).as_posix().encode() + b"\0")
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _study(
    kind: str,
    scenario: str | Path,
    cases: Sequence[Case],
    seeds: Sequence[int],
    drag: Sequence[bool],
    workers: int | None,
    progress: bool,
    base: SimConfig | None,
    scheduler: str | None = None,
) -> Study:
    if not cases or not seeds or not drag:
        raise ValueError("a study needs at least one case, one seed and one drag setting")
    config = load(scenario) if base is None else base
    tasks = [
        Task(i, case, int(seed), bool(d))
        for d in sorted(set(drag))
        for i, case in enumerate(cases)
        for seed in sorted(set(seeds))
    ]
    started = time.perf_counter()
    runs, n_workers = _run(config, tasks, workers, progress, scheduler)
    return Study(
        kind=kind,
        scenario=str(scenario),
        cases=tuple(cases),
        seeds=tuple(sorted(set(int(s) for s in seeds))),
        drag=tuple(sorted(set(bool(d) for d in drag))),
        runs=runs,
        workers=n_workers,
        wall_s=time.perf_counter() - started,
        cav_lanes=config.lane_change.cav_lanes,
    )


def configuration_study(
    base_scenario_path: str | Path = STUDY_SCENARIO,
    seeds: Sequence[int] = tuple(range(1, SEEDS_TABLE3 + 1)),
    drag_reduction: Sequence[bool] = DRAG_BOTH,
    configurations: Sequence[str] = CONFIGURATIONS,
    workers: int | None = None,
    progress: bool = True,
    base: SimConfig | None = None,
    *,
    scheduler: str | None = None,
) -> Study:
    """Table 3: no platooning and configurations A-E at the scenario's market penetration.

    `base` (a loaded scenario) replaces reading `base_scenario_path` (which is then only a label).
    `scheduler`: run on the Dask cluster at that address instead of local processes (`run_tasks`).
    """
    config = load(base_scenario_path) if base is None else base
    for name in configurations:
        if name not in PAPER_CONFIGURATIONS:
            raise ValueError(f"configuration {name!r} is not one of {', '.join(CONFIGURATIONS)}")
    cases = [
        Case("No Platooning" if c == "none" else c, c, config.cav_share) for c in configurations
    ]
    return _study(
        "table3",
        base_scenario_path,
        cases,
        seeds,
        drag_reduction,
        workers,
        progress,
        config,
        scheduler,
    )


def penetration_sweep(
    base_scenario_path: str | Path = STUDY_SCENARIO,
    penetrations_pct: Sequence[float] = PENETRATIONS_PCT,
    seeds: Sequence[int] = tuple(range(1, SEEDS_TABLE4 + 1)),
    configuration: str = "E",
    drag_reduction: Sequence[bool] = DRAG_BOTH,
    workers: int | None = None,
    progress: bool = True,
    base: SimConfig | None = None,
    *,
    scheduler: str | None = None,
) -> Study:
    """Table 4: configuration E (by default) at each market penetration (%, the first the
    baseline, normally 0); `scheduler` as in `configuration_study`."""
    if configuration not in PAPER_CONFIGURATIONS:
        raise ValueError(
            f"configuration {configuration!r} is not one of {', '.join(CONFIGURATIONS)}"
        )
    for p in penetrations_pct:
        if not 0.0 <= p <= 100.0:
            raise ValueError(f"penetration {p:g} %: must be 0..100")
    cases = [Case(f"{p:g}%", configuration, p / 100.0) for p in penetrations_pct]
    return _study(
        "table4",
        base_scenario_path,
        cases,
        seeds,
        drag_reduction,
        workers,
        progress,
        base,
        scheduler,
    )
