"""Running a study: every (case, seed) in a worker process, with a progress bar.

Each (case, seed) is one simulation, which books the fuel with and without the drag reduction,
in a worker process of a `ProcessPoolExecutor` (workers = os.cpu_count()). A run depends only on
its scenario, case and seed, and results are sorted by (drag switch, case, seed), so the outcome
does not depend on the number of workers or on the order in which runs finish.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import TextIO

from platoon.engine import PAPER_CONFIGURATIONS, SimConfig, Simulation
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
) -> tuple[RunResult, ...]:
    """Run every task in its own worker process; results sorted by `Task.key`.

    Workers are spawned (not forked), so a caller that holds threads or a ROS context is safe.
    """
    runs: dict[tuple[int, int], list[Task]] = {}  # one simulation per (case, seed)
    for t in tasks:
        runs.setdefault((t.case_index, t.seed), []).append(t)
    n_workers = max(1, min(workers or os.cpu_count() or 1, len(runs) or 1))
    bar = Progress(len(runs)) if progress else None
    results: list[RunResult] = []
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=n_workers, mp_context=context) as pool:
        futures = [pool.submit(run_task, base, group) for group in runs.values()]
        for done, future in enumerate(as_completed(futures), start=1):
            results.extend(future.result())
            if bar is not None:
                bar.update(done)
    if bar is not None:
        bar.close()
    return tuple(sorted(results, key=lambda r: r.task.key))


def _study(
    kind: str,
    scenario: str | Path,
    cases: Sequence[Case],
    seeds: Sequence[int],
    drag: Sequence[bool],
    workers: int | None,
    progress: bool,
    base: SimConfig | None,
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
    runs = run_tasks(config, tasks, workers, progress)
    return Study(
        kind=kind,
        scenario=str(scenario),
        cases=tuple(cases),
        seeds=tuple(sorted(set(int(s) for s in seeds))),
        drag=tuple(sorted(set(bool(d) for d in drag))),
        runs=runs,
        workers=max(1, min(workers or os.cpu_count() or 1, len(cases) * len(set(seeds)))),
        wall_s=time.perf_counter() - started,
    )


def configuration_study(
    base_scenario_path: str | Path = STUDY_SCENARIO,
    seeds: Sequence[int] = tuple(range(1, SEEDS_TABLE3 + 1)),
    drag_reduction: Sequence[bool] = DRAG_BOTH,
    configurations: Sequence[str] = CONFIGURATIONS,
    workers: int | None = None,
    progress: bool = True,
    base: SimConfig | None = None,
) -> Study:
    """Table 3: no platooning and configurations A-E at the scenario's market penetration.

    `base` (a loaded scenario) replaces reading `base_scenario_path` (which is then only a label).
    """
    config = load(base_scenario_path) if base is None else base
    for name in configurations:
        if name not in PAPER_CONFIGURATIONS:
            raise ValueError(f"configuration {name!r} is not one of {', '.join(CONFIGURATIONS)}")
    cases = [
        Case("No Platooning" if c == "none" else c, c, config.cav_share) for c in configurations
    ]
    return _study(
        "table3", base_scenario_path, cases, seeds, drag_reduction, workers, progress, config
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
) -> Study:
    """Table 4: configuration E (by default) at each market penetration (%, the first the
    baseline, normally 0)."""
    if configuration not in PAPER_CONFIGURATIONS:
        raise ValueError(
            f"configuration {configuration!r} is not one of {', '.join(CONFIGURATIONS)}"
        )
    for p in penetrations_pct:
        if not 0.0 <= p <= 100.0:
            raise ValueError(f"penetration {p:g} %: must be 0..100")
    cases = [Case(f"{p:g}%", configuration, p / 100.0) for p in penetrations_pct]
    return _study(
        "table4", base_scenario_path, cases, seeds, drag_reduction, workers, progress, base
    )
