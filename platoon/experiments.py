"""The paper's experiments: configurations A-E (Table 3), the market-penetration sweep (Table 4).

    python -m platoon.experiments table3|table4 [--quick] [--seeds N] [--out DIR]
                                                [--scenario PATH] [--workers N]
                                                [--penetrations 0,50,100] [--drag both|off|on]

Each study runs a corridor scenario (`scenarios/corridor_study.yaml`, or
`scenarios/corridor_quick.yaml` for `--quick`) once per (case, seed), booking the fuel with and
without the drag reduction in the same run, every run in a
worker process of a `ProcessPoolExecutor` (workers = os.cpu_count()), and keeps every run's
measures (the per-seed points of the paper's scatter plots, Figures 2-4). A case is a platooning
configuration of the paper's Table 2 (`none`, A-E, at the scenario's market penetration) or a
market penetration under configuration E. A run depends only on its scenario, case and seed, and
results are sorted by (drag switch, case, seed), so the outcome does not depend on the number of
workers or on the order in which runs finish.

Measures (the paper's, `platoon.metrics.moe`): per seed, the means over all vehicles that
completed their trip of travel time, delay (eq 18) and fuel; per case, the mean of those over the
seeds, and its percentage change against the baseline column (no platooning for Table 3, 0 % MPR
for Table 4): 100 (case - baseline) / baseline, negative for a reduction, as the paper prints.
For the scatter plots each seed's run is compared with the same seed's baseline (paired: the
arrivals of one seed are the same in every case, and its CAVs at a lower penetration are a subset
of those at a higher one, since `draw_arrivals` draws classes from the same uniforms).

The drag-reduction switch (`fuel.drag_reduction`, models.md s4) only changes the fuel booked, not
the motion, so travel time and delay are the same with and without it and the fuel difference is
the drag's share; the Markdown output shows both, so a reader sees which effects come from
smoother flow and which from drag.

Outputs (`write_outputs`): `<study>.md`, `<study>_drag_off.csv` / `<study>_drag_on.csv` in the
paper's layout (rows: travel time, delay, fuel, their % change; columns: cases), `runs.csv` (every
run), and for Table 4 `fig_travel_time.png`, `fig_delay.png`, `fig_fuel.png` (every seed as a
point, the fitted line, its slope in % per 100 % MPR and R^2), for Table 3
`fig_configurations.png` (the % changes as bars).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from platoon.corridor_scenario import load_corridor
from platoon.metrics import MEASURES, moe
from platoon.multilane import PAPER_CONFIGURATIONS, CorridorConfig, CorridorSimulation
from platoon.scenario import ScenarioError

ROOT = Path(__file__).resolve().parent.parent
STUDY_SCENARIO = ROOT / "scenarios" / "corridor_study.yaml"
QUICK_SCENARIO = ROOT / "scenarios" / "corridor_quick.yaml"

#: Table 3's columns: the baseline, then the configurations of Table 2.
CONFIGURATIONS = ("none", "A", "B", "C", "D", "E")
#: Table 4's market penetrations, %.
PENETRATIONS_PCT: tuple[float, ...] = (0, 1, 5, 10, 15, 20, 30, 40, 50, 60, 70, 80, 90, 100)
QUICK_PENETRATIONS_PCT: tuple[float, ...] = (0, 50, 100)
SEEDS_TABLE3 = 3  #: the paper's Table 3: "three different seeds"
SEEDS_TABLE4 = 6  #: the paper's Table 4: "six different seeds"
QUICK_SEEDS = 2
DRAG_BOTH: tuple[bool, ...] = (False, True)

#: Row labels of the paper's tables, per measure.
MEASURE_LABELS = {
    "travel_time_s": "Travel Time (s)",
    "delay_s": "Total Delay (s)",
    "fuel_l": "Fuel (l)",
}
CHANGE_LABELS = {
    "travel_time_s": "Travel Time Reduction (%)",
    "delay_s": "Delay Reduction (%)",
    "fuel_l": "Fuel Consumption Reduction (%)",
}
_DIGITS = {"travel_time_s": 2, "delay_s": 2, "fuel_l": 4}

#: The paper's Table 3 (means; % change vs no platooning), for comparison in the Markdown.
PAPER_TABLE3: dict[str, tuple[float, ...]] = {
    "travel_time_s": (1032.60, 1056.01, 1085.74, 993.30, 1036.55, 952.64),
    "delay_s": (561.70, 566.21, 587.20, 513.40, 568.03, 485.30),
    "fuel_l": (0.89, 0.74, 0.84, 0.88, 0.88, 0.79),
}
PAPER_TABLE3_CHANGE: dict[str, tuple[float, ...]] = {
    "travel_time_s": (2.27, 5.15, -3.81, 0.38, -7.74),
    "delay_s": (0.80, 4.54, -8.60, 1.13, -13.60),
    "fuel_l": (-16.48, -5.50, -1.19, -0.72, -11.42),
}
#: The paper's Table 4 % changes vs 0 % MPR, at PENETRATIONS_PCT[1:].
PAPER_TABLE4_CHANGE: dict[str, tuple[float, ...]] = {
    "travel_time_s": (2.19, -0.67, 0.36, 1.92, 1.50, -3.93, -2.52, -0.75, -4.21, -3.31, -5.02,
                      -1.81, 0.85),
    "delay_s": (3.60, -1.50, 1.02, 3.19, 2.14, -7.27, -4.28, -1.07, -7.25, -5.91, -9.40, -4.16,
                0.64),
    "fuel_l": (1.28, -0.59, 0.17, 0.72, 0.18, -3.61, -3.02, -2.58, -5.63, -5.91, -8.17, -7.09,
               -6.15),
}  # fmt: skip
#: The paper's fitted slopes (% per 100 % MPR) and R^2 of Figures 2-4 (p. 12).
PAPER_FITS = {"travel_time_s": (-3.5, 0.23), "delay_s": (-6.9, 0.28), "fuel_l": (-9.0, 0.87)}


# ---- what is run --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One column of a table: a platooning configuration at a market penetration."""

    label: str  #: column header ("No Platooning", "A", ..., or "30%")
    configuration: str  #: a key of PAPER_CONFIGURATIONS
    penetration: float  #: CAV share, 0..1


@dataclass(frozen=True)
class Task:
    """One run: a case (index into the study's cases), a seed and the drag switch."""

    case_index: int
    case: Case
    seed: int
    drag_reduction: bool

    @property
    def key(self) -> tuple[bool, int, int]:
        """The order of results: drag switch, case, seed."""
        return (self.drag_reduction, self.case_index, self.seed)


@dataclass(frozen=True)
class RunResult:
    """What one run gives: the paper's measures over all vehicles, and its health."""

    task: Task
    travel_time_s: float  #: mean over the vehicles that completed their trip
    delay_s: float
    fuel_l: float
    vehicles: int  #: completed trips
    cav_vehicles: int
    mean_distance_m: float  #: mean trip length
    mean_entry_wait_s: float  #: mean wait at the origin before entering (not in travel time)
    arrived: int  #: demand arrivals
    on_road_at_end: int  #: vehicles still driving at the end (not in the measures)
    queued_at_end: int  #: vehicles still waiting at their origin at the end
    collisions: int
    missed_exits: int
    lane_changes: int
    min_gap_m: float
    wall_s: float = field(default=0.0, compare=False)  #: the run's wall time (not a result)

    def measure(self, name: str) -> float:
        """One of MEASURES by name."""
        return float(getattr(self, name))


def task_config(base: CorridorConfig, task: Task) -> CorridorConfig:
    """The run of a (case, seed) on the base scenario (drag off: one run books both fuels)."""
    model = replace(base.model, fuel=replace(base.model.fuel, drag_reduction=False))
    return replace(
        base,
        model=model,
        seed=task.seed,
        cav_share=task.case.penetration,
        policy=PAPER_CONFIGURATIONS[task.case.configuration],
        record_trajectories=False,
    )


def run_task(base: CorridorConfig, tasks: Sequence[Task]) -> list[RunResult]:
    """Run one (case, seed) of a study on the base scenario (in a worker process) and give a
    result per drag switch of `tasks` (all of that case and seed): the switch changes only the
    fuel booked, so one simulation books both (`fuel_l` off, `fuel_drag_on_l` on)."""
    started = time.perf_counter()
    result = CorridorSimulation(task_config(base, tasks[0])).run()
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
    base: CorridorConfig,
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


# ---- studies ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Study:
    """A study's cases, seeds, drag switches and every run's result (sorted by `Task.key`)."""

    kind: str  #: "table3" or "table4"
    scenario: str
    cases: tuple[Case, ...]  #: the columns; the first is the baseline
    seeds: tuple[int, ...]
    drag: tuple[bool, ...]
    runs: tuple[RunResult, ...]
    workers: int = field(default=1, compare=False)
    wall_s: float = field(default=0.0, compare=False)

    def run_of(self, case_index: int, seed: int, drag: bool) -> RunResult:
        """The run of one case, seed and drag switch."""
        for r in self.runs:
            if r.task.key == (drag, case_index, seed):
                return r
        raise KeyError((case_index, seed, drag))


def _study(
    kind: str,
    scenario: str | Path,
    cases: Sequence[Case],
    seeds: Sequence[int],
    drag: Sequence[bool],
    workers: int | None,
    progress: bool,
    base: CorridorConfig | None,
) -> Study:
    if not cases or not seeds or not drag:
        raise ValueError("a study needs at least one case, one seed and one drag setting")
    config = load_corridor(scenario) if base is None else base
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
    base: CorridorConfig | None = None,
) -> Study:
    """Table 3: no platooning and configurations A-E at the scenario's market penetration.

    `base` (a loaded scenario) replaces reading `base_scenario_path` (which is then only a label).
    """
    config = load_corridor(base_scenario_path) if base is None else base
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
    base: CorridorConfig | None = None,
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


# ---- tables and fits ----------------------------------------------------------------------------
def percent_change(value: float, baseline: float) -> float:
    """100 (value - baseline) / baseline: negative for a reduction, as in the paper's tables."""
    return 100.0 * (value - baseline) / baseline


@dataclass(frozen=True)
class Table:
    """A table in the paper's layout: per column, the mean over the seeds of each measure, and its
    % change against the first column (None there)."""

    columns: tuple[str, ...]
    means: dict[str, tuple[float, ...]]
    change_pct: dict[str, tuple[float | None, ...]]

    def rows(self) -> list[tuple[str, list[str]]]:
        """Row label and formatted cells, the paper's six rows."""
        out = [
            (MEASURE_LABELS[m], [f"{v:.{_DIGITS[m]}f}" for v in self.means[m]]) for m in MEASURES
        ]
        out += [
            (CHANGE_LABELS[m], ["" if v is None else f"{v:.2f}" for v in self.change_pct[m]])
            for m in MEASURES
        ]
        return out


def table(study: Study, drag: bool) -> Table:
    """The study's table for one drag switch."""
    means: dict[str, tuple[float, ...]] = {}
    change: dict[str, tuple[float | None, ...]] = {}
    for m in MEASURES:
        col = tuple(
            float(np.mean([study.run_of(i, s, drag).measure(m) for s in study.seeds]))
            for i in range(len(study.cases))
        )
        means[m] = col
        change[m] = (None, *(percent_change(v, col[0]) for v in col[1:]))
    return Table(tuple(c.label for c in study.cases), means, change)


def seed_changes(study: Study, drag: bool, measure: str) -> tuple[list[float], list[float]]:
    """The scatter points: (penetration %, % change of one seed's run against the same seed's
    baseline run), for every non-baseline case and seed."""
    x: list[float] = []
    y: list[float] = []
    for i, case in enumerate(study.cases[1:], start=1):
        for s in study.seeds:
            base = study.run_of(0, s, drag).measure(measure)
            x.append(100.0 * case.penetration)
            y.append(percent_change(study.run_of(i, s, drag).measure(measure), base))
    return x, y


@dataclass(frozen=True)
class Fit:
    """A least-squares line y = slope x / 100 + intercept over penetration x in %: slope in %
    per 100 % MPR (the paper's figure captions), and R^2."""

    slope_pct_per_100: float
    intercept_pct: float
    r2: float


def fit_line(x_pct: Sequence[float], y_pct: Sequence[float]) -> Fit:
    """Fit y against x (both %); NaN where fewer than two distinct x."""
    x = np.asarray(x_pct, dtype=np.float64) / 100.0
    y = np.asarray(y_pct, dtype=np.float64)
    if x.size < 2 or np.ptp(x) == 0.0:
        return Fit(math.nan, math.nan, math.nan)
    slope, intercept = np.polyfit(x, y, 1)
    residual = y - (slope * x + intercept)
    total = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(residual**2)) / total if total > 0.0 else math.nan
    return Fit(float(slope), float(intercept), r2)


# ---- outputs ------------------------------------------------------------------------------------
def _drag_name(drag: bool) -> str:
    return "drag_on" if drag else "drag_off"


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def _fmt(v: float, digits: int = 2) -> str:
    return "n/a" if not math.isfinite(v) else f"{v:.{digits}f}"


def markdown(study: Study) -> str:
    """The study as Markdown: the paper-layout table per drag switch, the drag's share of the fuel
    change, the fits (Table 4), the paper's numbers, and the runs' health."""
    title = (
        "Table 3: platooning configurations"
        if study.kind == "table3"
        else ("Table 4: market penetration, configuration " + study.cases[-1].configuration)
    )
    lines = [
        f"# {title}",
        "",
        f"Scenario `{study.scenario}`, seeds {', '.join(map(str, study.seeds))}; "
        f"{len({(r.task.case_index, r.task.seed) for r in study.runs})} simulations on "
        f"{study.workers} workers in {study.wall_s:.0f} s. Means over "
        "all vehicles that completed their trip, averaged over the seeds; % change against the "
        f"first column (negative = reduction).",
    ]
    if study.kind == "table3":
        lines.append(f"Market penetration {100.0 * study.cases[0].penetration:g} %.")
    tables = {d: table(study, d) for d in study.drag}
    for d, tab in tables.items():
        what = "flow and platoon drag reduction" if d else "the flow alone, no drag reduction"
        lines += ["", f"## fuel.drag_reduction: {str(d).lower()} ({what})", ""]
        lines += _md_table(["", *tab.columns], [[label, *cells] for label, cells in tab.rows()])
    if len(tables) == 2:
        off, on = tables[False], tables[True]
        lines += [
            "",
            "## Flow or drag",
            "",
            "Travel time and delay do not depend on the switch (drag only changes the fuel "
            "booked); the fuel change splits into the flow's part (switch off) and the drag's.",
            "",
        ]

        def cells(values: Sequence[float | None]) -> list[str]:
            return [_fmt(v if v is not None else math.nan) for v in values[1:]]

        fuel_off, fuel_on = off.change_pct["fuel_l"], on.change_pct["fuel_l"]
        rows = [
            ["Travel time change (%), either", *cells(off.change_pct["travel_time_s"])],
            ["Delay change (%), either", *cells(off.change_pct["delay_s"])],
            ["Fuel change (%), drag off: the flow's part", *cells(fuel_off)],
            ["Fuel change (%), drag on: flow and drag", *cells(fuel_on)],
            [
                "Fuel change from drag (points)",
                *cells(
                    [
                        None if x is None or y is None else y - x
                        for x, y in zip(fuel_off, fuel_on, strict=True)
                    ]
                ),
            ],
        ]
        lines += _md_table(["", *off.columns[1:]], rows)
    if study.kind == "table4" and len(study.cases) > 1:
        lines += ["", "## Fitted slopes (every seed a point, baseline excluded)", ""]
        rows = []
        for m in MEASURES:
            row = [MEASURE_LABELS[m].split(" (")[0]]
            for d in study.drag:
                fit = fit_line(*seed_changes(study, d, m))
                row += [_fmt(fit.slope_pct_per_100), _fmt(fit.r2)]
            row += [f"{PAPER_FITS[m][0]:g}", f"{PAPER_FITS[m][1]:g}"]
            rows.append(row)
        header = ["measure"]
        for d in study.drag:
            header += [f"slope, {_drag_name(d)} (% per 100 % MPR)", f"R^2, {_drag_name(d)}"]
        lines += _md_table([*header, "paper slope", "paper R^2"], rows)
    lines += ["", "## The paper's numbers", ""]
    if study.kind == "table3":
        cols = ["No Platooning", "A", "B", "C", "D", "E"]
        rows = [[MEASURE_LABELS[m], *(f"{v:g}" for v in PAPER_TABLE3[m])] for m in MEASURES]
        rows += [
            [CHANGE_LABELS[m], "", *(f"{v:g}" for v in PAPER_TABLE3_CHANGE[m])] for m in MEASURES
        ]
        lines += _md_table(["", *cols], rows)
    else:
        cols = [f"{p:g}%" for p in PENETRATIONS_PCT[1:]]
        rows = [[CHANGE_LABELS[m], *(f"{v:g}" for v in PAPER_TABLE4_CHANGE[m])] for m in MEASURES]
        lines += _md_table(["", *cols], rows)
    lines += ["", "## Runs", ""]
    total = sum(r.vehicles for r in study.runs)
    dist = float(np.mean([r.mean_distance_m for r in study.runs])) / 1000.0
    wait = float(np.mean([r.mean_entry_wait_s for r in study.runs]))
    left = sum(r.on_road_at_end + r.queued_at_end for r in study.runs)
    lines += [
        f"- completed trips: {total} over {len(study.runs)} (simulation, drag switch) rows; "
        f"mean trip {dist:.2f} km; "
        f"mean wait at the origin before entering {wait:.1f} s (not in travel time)",
        f"- vehicles left on the road or queued at the end (not in the measures): {left}",
        f"- collisions: {sum(r.collisions for r in study.runs)}; missed exits: "
        f"{sum(r.missed_exits for r in study.runs)}; smallest bumper gap "
        f"{min(r.min_gap_m for r in study.runs):.2f} m",
        "- every run: `runs.csv`",
    ]
    return "\n".join(lines) + "\n"


RUN_FIELDS = (
    "drag_reduction",
    "case",
    "configuration",
    "penetration_pct",
    "seed",
    "travel_time_s",
    "delay_s",
    "fuel_l",
    "vehicles",
    "cav_vehicles",
    "mean_distance_m",
    "mean_entry_wait_s",
    "arrived",
    "on_road_at_end",
    "queued_at_end",
    "collisions",
    "missed_exits",
    "lane_changes",
    "min_gap_m",
    "wall_s",
)


def _run_row(r: RunResult) -> list[Any]:
    t = r.task
    head: list[Any] = [
        str(t.drag_reduction).lower(),
        t.case.label,
        t.case.configuration,
        f"{100.0 * t.case.penetration:g}",
        t.seed,
    ]
    return head + [getattr(r, name) for name in RUN_FIELDS[5:]]


def _plot_fits(study: Study, out_dir: Path) -> list[Path]:
    """Table 4's scatter plots (paper Figures 2-4): every seed a point, the fitted line, slope and
    R^2 on the figure; one figure per measure, a series per drag switch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = {"travel_time_s": "travel_time", "delay_s": "delay", "fuel_l": "fuel"}
    titles = {"travel_time_s": "travel time", "delay_s": "delay", "fuel_l": "fuel consumption"}
    paths = []
    for m in MEASURES:
        fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
        notes = []
        for d, colour, marker in ((False, "tab:blue", "o"), (True, "tab:orange", "^")):
            if d not in study.drag:
                continue
            x, y = seed_changes(study, d, m)
            fit = fit_line(x, y)
            label = "drag reduction on" if d else "drag reduction off"
            ax.scatter(x, y, s=18, c=colour, marker=marker, alpha=0.75, label=label)
            if math.isfinite(fit.slope_pct_per_100):
                xs = np.array([min(x), max(x)])
                ax.plot(xs, fit.slope_pct_per_100 * xs / 100.0 + fit.intercept_pct, c=colour)
                notes.append(
                    f"{label}: slope {fit.slope_pct_per_100:+.2f} % per 100 % MPR, "
                    f"R$^2$ = {_fmt(fit.r2)}"
                )
        ax.axhline(0.0, c="0.6", lw=0.8)
        ax.set_xlabel("market penetration rate of CAVs (%)")
        ax.set_ylabel(f"change in {titles[m]} (%)")
        ax.set_title(f"Change in {titles[m]}, all vehicles (paper slope {PAPER_FITS[m][0]:g} %)")
        ax.text(
            0.02, 0.02, "\n".join(notes), transform=ax.transAxes, fontsize=8, va="bottom",
            bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.8"},
        )  # fmt: skip
        ax.legend(loc="upper right", fontsize=8)
        fig.tight_layout()
        path = out_dir / f"fig_{names[m]}.png"
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths


def _plot_configurations(study: Study, out_dir: Path) -> list[Path]:
    """Table 3 as bars: % change of each measure per configuration, per drag switch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(MEASURES), figsize=(11.0, 3.8), dpi=110, sharey=False)
    labels = [c.label for c in study.cases[1:]]
    xs = np.arange(len(labels))
    for ax, m in zip(axes, MEASURES, strict=True):
        width = 0.8 / len(study.drag)
        for k, d in enumerate(study.drag):
            values = [v or 0.0 for v in table(study, d).change_pct[m][1:]]
            ax.bar(xs + (k - (len(study.drag) - 1) / 2) * width, values, width,
                   label="drag reduction on" if d else "drag reduction off")  # fmt: skip
        ax.axhline(0.0, c="0.4", lw=0.8)
        ax.set_xticks(xs, labels)
        ax.set_title(CHANGE_LABELS[m].replace(" Reduction", " change"), fontsize=9)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    path = out_dir / "fig_configurations.png"
    fig.savefig(path)
    plt.close(fig)
    return [path]


def write_outputs(results: Study, out_dir: str | Path) -> list[Path]:
    """Write the study's tables (CSV per drag switch, Markdown with both), every run (CSV) and
    its figures (PNG) to `out_dir` (created); returns the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for d in results.drag:
        path = out / f"{results.kind}_{_drag_name(d)}.csv"
        tab = table(results, d)
        with path.open("w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(["", *tab.columns])
            for label, cells in tab.rows():
                w.writerow([label, *cells])
        written.append(path)
    path = out / "runs.csv"
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(RUN_FIELDS)
        for r in results.runs:
            w.writerow(_run_row(r))
    written.append(path)
    path = out / f"{results.kind}.md"
    path.write_text(markdown(results), encoding="utf-8")
    written.append(path)
    path = out / "study.json"
    save_study(results, path)
    written.append(path)
    if results.kind == "table4" and len(results.cases) > 1:
        written += _plot_fits(results, out)
    elif results.kind == "table3" and len(results.cases) > 1:
        written += _plot_configurations(results, out)
    return written


def save_study(study: Study, path: Path) -> None:
    """The whole study as JSON (`load_study` reads it back), for reports without re-running."""
    path.write_text(json.dumps(asdict(study), indent=1) + "\n", encoding="utf-8")


def load_study(path: str | Path) -> Study:
    """A study written by `save_study` (ValueError naming the file if it is not one)."""
    try:
        d = json.loads(Path(path).read_text(encoding="utf-8"))
        cases = tuple(Case(**c) for c in d["cases"])
        runs = []
        for r in d["runs"]:
            t = r.pop("task")
            runs.append(RunResult(task=Task(t["case_index"], Case(**t["case"]), t["seed"],
                                            t["drag_reduction"]), **r))  # fmt: skip
        return Study(d["kind"], d["scenario"], cases, tuple(d["seeds"]), tuple(d["drag"]),
                     tuple(runs), d["workers"], d["wall_s"])  # fmt: skip
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a study written by `platoon study` ({exc})") from None


def merge_studies(a: Study, b: Study) -> Study:
    """One study from two runs of the same study on different seeds (ValueError otherwise)."""
    if (a.kind, a.cases, a.drag, Path(a.scenario).name) != (
        b.kind, b.cases, b.drag, Path(b.scenario).name
    ):  # fmt: skip
        raise ValueError("not the same study (kind, cases, drag switches and scenario must match)")
    if set(a.seeds) & set(b.seeds):
        raise ValueError(f"seeds overlap: {sorted(set(a.seeds) & set(b.seeds))}")
    return replace(
        a,
        seeds=tuple(sorted(a.seeds + b.seeds)),
        runs=tuple(sorted(a.runs + b.runs, key=lambda r: r.task.key)),
        workers=max(a.workers, b.workers),
        wall_s=a.wall_s + b.wall_s,
    )


# ---- command ------------------------------------------------------------------------------------
class UsageError(Exception):
    """Bad arguments: one line `platoon: error: ...`, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> Any:  # one line, exit 2 (not argparse's usage block)
        raise UsageError(message)


def _penetrations(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"not a comma-separated list of numbers: {text!r}"
        ) from None
    if not values or any(not 0.0 <= v <= 100.0 for v in values):
        raise argparse.ArgumentTypeError(f"penetrations must be 0..100 %, got {text!r}")
    return values


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def build_parser(prog: str = "platoon study") -> argparse.ArgumentParser:
    """The study command's arguments."""
    p = _Parser(prog=prog, description="The paper's experiments: Table 3 (configurations A-E) "
                "or Table 4 (market-penetration sweep), with tables and figures.")  # fmt: skip
    p.add_argument("study", choices=("table3", "table4"))
    p.add_argument("--quick", action="store_true",
                   help=f"quick profile: {QUICK_SEEDS} seeds, MPR "
                   f"{'/'.join(f'{v:g}' for v in QUICK_PENETRATIONS_PCT)} %%, the short scenario "
                   "corridor_quick.yaml (well under a minute on 2 cores)")  # fmt: skip
    p.add_argument("--seeds", type=_positive, help="seeds 1..N (default 3 for table3, 6 for "
                   f"table4, {QUICK_SEEDS} with --quick)")  # fmt: skip
    p.add_argument("--first-seed", type=_positive, default=1, help="seeds start here (default 1)")
    p.add_argument("--merge-with", type=Path, metavar="DIR",
                   help="add this run's seeds to the study in DIR (its study.json) and write the "
                   "whole to --out: a study grown seed by seed")  # fmt: skip
    p.add_argument("--out", type=Path, help="output folder (default recordings/studies/STUDY)")
    p.add_argument("--scenario", type=Path, help="corridor scenario (default corridor_study.yaml,"
                   " corridor_quick.yaml with --quick)")  # fmt: skip
    p.add_argument("--workers", type=_positive, help="worker processes (default: CPU count)")
    p.add_argument(
        "--penetrations",
        type=_penetrations,
        help="table4: comma-separated MPRs in %%, the first the baseline",
    )
    p.add_argument(
        "--drag",
        choices=("both", "off", "on"),
        default="both",
        help="fuel.drag_reduction setting(s) to run (default both)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    return p


def main(argv: Sequence[str] | None = None, prog: str = "platoon study") -> int:
    """Run a study and write its outputs; prints the Markdown and the output folder."""
    try:
        args = build_parser(prog).parse_args(list(sys.argv[1:] if argv is None else argv))
        scenario = args.scenario or (QUICK_SCENARIO if args.quick else STUDY_SCENARIO)
        try:
            base = load_corridor(scenario)
        except ScenarioError as exc:
            raise UsageError(f"scenario {scenario}: {exc}") from None
        if args.penetrations is not None and args.study != "table4":
            raise UsageError("--penetrations: only for table4")
        default_seeds = SEEDS_TABLE3 if args.study == "table3" else SEEDS_TABLE4
        n_seeds = args.seeds or (QUICK_SEEDS if args.quick else default_seeds)
        seeds = tuple(range(args.first_seed, args.first_seed + n_seeds))
        earlier = None
        if args.merge_with is not None:
            try:
                earlier = load_study(Path(args.merge_with) / "study.json")
            except ValueError as exc:
                raise UsageError(f"--merge-with: {exc}") from None
        drag = {"both": DRAG_BOTH, "off": (False,), "on": (True,)}[args.drag]
        out = args.out or ROOT / "recordings" / "studies" / (
            args.study + ("_quick" if args.quick else "")
        )
        try:  # before a long study, not after it
            Path(out).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"--out {out}: cannot create: {exc.strerror or exc}") from None
        progress = not args.no_progress
        if args.study == "table3":
            study = configuration_study(
                scenario, seeds, drag, workers=args.workers, progress=progress, base=base
            )
        else:
            pens = args.penetrations or (
                QUICK_PENETRATIONS_PCT if args.quick else PENETRATIONS_PCT
            )
            study = penetration_sweep(
                scenario,
                pens,
                seeds,
                "E",
                drag,
                workers=args.workers,
                progress=progress,
                base=base,
            )
        if earlier is not None:
            try:
                study = merge_studies(earlier, study)
            except ValueError as exc:
                raise UsageError(f"--merge-with {args.merge_with}: {exc}") from None
        try:
            write_outputs(study, out)
        except OSError as exc:
            raise UsageError(f"--out {out}: cannot write: {exc.strerror or exc}") from None
    except UsageError as exc:
        print(f"platoon: error: {exc}", file=sys.stderr)
        return 2
    print(markdown(study))
    print(f"outputs: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(prog="python -m platoon.experiments"))
