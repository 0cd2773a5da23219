"""A study's files: the tables as CSV and Markdown, every run as CSV, the study as JSON, figures.

`write_outputs` writes `<study>.md`, `<study>_drag_off.csv` / `<study>_drag_on.csv` in the
paper's layout (rows: travel time, delay, fuel, their % change; columns: cases), `runs.csv` (every
run), `study.json` (`studies.study.save_study`) and the figures (`studies.figures`).

The drag-reduction switch (`fuel.drag_reduction`, models.md s4) only changes the fuel booked, not
the motion, so travel time and delay are the same with and without it and the fuel difference is
the drag's share; the Markdown output shows both, so a reader sees which effects come from
smoother flow and which from drag.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from platoon.metrics import MEASURES
from studies.cases import (
    LANE_READING,
    PAPER_FITS,
    PAPER_TABLE3,
    PAPER_TABLE3_CHANGE,
    PAPER_TABLE4_CHANGE,
    PENETRATIONS_PCT,
)
from studies.figures import plot_configurations, plot_fits
from studies.study import RunResult, Study, save_study
from studies.tables import (
    CHANGE_LABELS,
    MEASURE_LABELS,
    fit_line,
    fmt_number,
    seed_changes,
    table,
)


def _drag_name(drag: bool) -> str:
    return "drag_on" if drag else "drag_off"


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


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
    reading = LANE_READING.get(study.cav_lanes, study.cav_lanes)
    lines.append(f"Lane reading `{study.cav_lanes}`: {reading}.")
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
            return [fmt_number(v if v is not None else math.nan) for v in values[1:]]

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
                row += [fmt_number(fit.slope_pct_per_100), fmt_number(fit.r2)]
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


#: The columns of `runs.csv`, one row per (simulation, drag switch).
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
    "join_attempts",
    "joins",
    "follower_share",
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
        written += plot_fits(results, out)
    elif results.kind == "table3" and len(results.cases) > 1:
        written += plot_configurations(results, out)
    return written
