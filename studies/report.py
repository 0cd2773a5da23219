"""The results document: our Tables 3 and 4 beside the paper's, the SUMO comparison, discussion.

    platoon report [--table3 DIR] [--table4 DIR] [--table3-dedicated DIR]
                   [--table4-dedicated DIR] [--sumo DIR ...] [--out docs/results.md]

The studies are run in the paper's lane reading (CAVs choose lanes freely, `--cav-lanes free`)
and, beside it, with dedicated platooning lanes (`--cav-lanes dedicated`). Every number comes
from the studies' outputs (`study.json`, written by `platoon study`) and the
SUMO comparison (`sumo_compare.md`, written by `bench/sumo_compare.py`); nothing is typed in. The
discussion is `docs/discussion.md`, whose `{{key}}` placeholders are filled with the studies'
numbers (`values`; an unknown key is an error), so its prose cannot drift from the tables. The
figures are copied next to the document (`docs/figures/`).
"""

from __future__ import annotations

import argparse
import math
import re
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from platoon.metrics import MEASURES
from studies.cases import (
    CONFIGURATIONS,
    LANE_READING,
    PAPER_FITS,
    PAPER_TABLE3,
    PAPER_TABLE3_CHANGE,
    PAPER_TABLE4_CHANGE,
    PENETRATIONS_PCT,
    ROOT,
)
from studies.study import Study, load_study
from studies.tables import CHANGE_LABELS, MEASURE_LABELS, fit_line, seed_changes, table

DOCS = ROOT / "docs"
DEFAULT_TABLE3 = ROOT / "recordings" / "studies" / "table3"
DEFAULT_TABLE4 = ROOT / "recordings" / "studies" / "table4"
DEFAULT_TABLE3_DEDICATED = ROOT / "recordings" / "studies" / "table3_dedicated"
DEFAULT_TABLE4_DEDICATED = ROOT / "recordings" / "studies" / "table4_dedicated"
DEFAULT_SUMO = ROOT / "recordings" / "sumo_compare"
#: The paper's no-platooning means quoted by the issue (per vehicle): travel time, delay, fuel.
PAPER_BASELINE = {"travel_time_s": 986.0, "delay_s": 520.0, "fuel_l": 0.86}
_SHORT = {"travel_time_s": "travel time (s)", "delay_s": "delay (s)", "fuel_l": "fuel (l)"}
#: per-run books a discussion may quote per case (`values`)
_PER_RUN = ("lane_changes", "mean_entry_wait_s", "missed_exits", "join_attempts", "joins",
            "follower_share")  # fmt: skip
_PLACEHOLDER = re.compile(r"\{\{\s*([A-Za-z0-9_.%-]+)\s*\}\}")


class ReportError(Exception):
    """Missing or unreadable input: one line, exit code 2."""


def _f(value: float | None, digits: int = 2) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _md(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    return [
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *("| " + " | ".join(r) + " |" for r in rows),
    ]


def _digits(measure: str) -> int:
    return 3 if measure == "fuel_l" else 1


def _health(study: Study) -> dict[str, float]:
    runs = study.runs
    return {
        "runs": float(len({(r.task.case_index, r.task.seed) for r in runs})),
        "wall_s": study.wall_s,
        "workers": float(study.workers),
        "collisions": float(sum(r.collisions for r in runs)),
        "min_gap_m": min(r.min_gap_m for r in runs),
        "trip_km": float(np.mean([r.mean_distance_m for r in runs])) / 1000.0,
        "entry_wait_s": float(np.mean([r.mean_entry_wait_s for r in runs])),
        "left_over": float(sum(r.on_road_at_end + r.queued_at_end for r in runs)),
        "trips": float(sum(r.vehicles for r in runs if not r.task.drag_reduction)),
    }


def _variants(
    table3: Study | None, table4: Study | None, table3d: Study | None, table4d: Study | None
) -> list[tuple[str, Study]]:
    """The studies by their key prefix: t3, t4 (the default reading), t3d, t4d (dedicated)."""
    named = (("t3", table3), ("t4", table4), ("t3d", table3d), ("t4d", table4d))
    return [(name, study) for name, study in named if study is not None]


def values(
    table3: Study | None,
    table4: Study | None,
    table3d: Study | None = None,
    table4d: Study | None = None,
) -> dict[str, float]:
    """The numbers the discussion may quote, by key (`t3d.` and `t4d.` for the studies with
    dedicated platooning lanes, as `t3.` and `t4.`):

    - `t3.<column>.<measure>` mean, `t3.<column>.<measure>.pct` % change (drag off), `.pct_on`
      with drag reduction; columns `none`, `A`..`E`; measures travel_time_s, delay_s, fuel_l;
    - `t4.<mpr>.<measure>.pct` / `.pct_on` (mpr as `50`), `t4.0.<measure>` the baseline means;
    - `t4.fit.<measure>.slope` / `.r2` (drag off), `.slope_on` / `.r2_on`;
    - `t3.<column>.<x>` per-run means of lane_changes, mean_entry_wait_s, missed_exits,
      join_attempts, joins, follower_share (`.follower_pct`: as %);
    - `t3.<x>` and `t4.<x>` for runs, wall_s, workers, collisions, min_gap_m, trip_km,
      entry_wait_s, left_over, trips; `t3.none.delay_share_pct` delay / travel time.
    """
    out: dict[str, float] = {}
    for name, study in _variants(table3, table4, table3d, table4d):
        for k, v in _health(study).items():
            out[f"{name}.{k}"] = v
        tabs = {d: table(study, d) for d in study.drag}
        off = tabs.get(False) or next(iter(tabs.values()))
        for i, case in enumerate(study.cases):
            col = case.configuration if study.kind == "table3" else f"{100.0 * case.penetration:g}"
            runs = [r for r in study.runs if r.task.key[:2] == (study.drag[0], i)]
            for k in _PER_RUN:
                out[f"{name}.{col}.{k}"] = float(np.mean([getattr(r, k) for r in runs]))
            out[f"{name}.{col}.follower_pct"] = 100.0 * out[f"{name}.{col}.follower_share"]
            for m in MEASURES:
                out[f"{name}.{col}.{m}"] = off.means[m][i]
                for d, suffix in ((False, "pct"), (True, "pct_on")):
                    change = tabs[d].change_pct[m][i] if d in tabs else None
                    if change is not None:
                        out[f"{name}.{col}.{m}.{suffix}"] = change
        if study.kind == "table3":
            base = off.means
            share = 100.0 * base["delay_s"][0] / base["travel_time_s"][0]
            out[f"{name}.none.delay_share_pct"] = share
        if study.kind == "table4" and len(study.cases) > 1:
            for m in MEASURES:
                for d, suffix in ((False, ""), (True, "_on")):
                    if d in tabs:
                        fit = fit_line(*seed_changes(study, d, m))
                        out[f"{name}.fit.{m}.slope{suffix}"] = fit.slope_pct_per_100
                        out[f"{name}.fit.{m}.r2{suffix}"] = fit.r2
    return out


def fill(text: str, numbers: dict[str, float]) -> str:
    """Replace every `{{key}}` by its number: counts as integers, litres to 3 decimals, seconds
    and km to 1, the rest (percentages, R^2) to 2."""

    def one(match: re.Match[str]) -> str:
        key = match.group(1)
        if key not in numbers:
            raise ReportError(f"docs/discussion.md: unknown number {{{{{key}}}}}")
        v = numbers[key]
        counts = (".runs", ".workers", ".collisions", ".left_over", ".trips", "lane_changes")
        if key.endswith(counts + ("missed_exits", "join_attempts", ".joins")):
            return f"{v:,.0f}"
        digits = 3 if key.endswith("fuel_l") else 1 if key.endswith(("_s", "_km")) else 2
        return _f(v, digits)

    return _PLACEHOLDER.sub(one, text)


def _reading(study: Study) -> str:
    return LANE_READING.get(study.cav_lanes, study.cav_lanes)


def _figure(study: Study, name: str) -> str:
    """A study's figure as copied to docs/figures (the dedicated variant's prefixed)."""
    return f"figures/{'dedicated_' if study.cav_lanes == 'dedicated' else ''}{name}.png"


def _table3_section(study: Study) -> list[str]:
    tabs = {d: table(study, d) for d in study.drag}
    cols = [c.label for c in study.cases]
    paper = [CONFIGURATIONS.index(c.configuration) for c in study.cases]  # the paper's column
    lines = [f"## Table 3: configurations A-E; {_reading(study)}", ""]
    lines.append(
        f"Market penetration {100.0 * study.cases[0].penetration:g} %; seeds "
        f"{', '.join(map(str, study.seeds))}; means over the seeds of the per-run means over all "
        "vehicles that completed their trip. Ours first, the paper's (its Table 3) in brackets."
    )
    lines.append("")
    rows = []
    for m in MEASURES:
        for d, tab in tabs.items():
            label = f"{MEASURE_LABELS[m]}{', drag reduction' if d else ''}"
            if m != "fuel_l" and d:
                continue  # drag changes only the fuel
            cells = [
                f"{_f(tab.means[m][i], _digits(m))} ({PAPER_TABLE3[m][paper[i]]:g})"
                for i in range(len(cols))
            ]
            rows.append([label, *cells])
    for m in MEASURES:
        for d, tab in tabs.items():
            if m != "fuel_l" and d:
                continue
            label = f"{CHANGE_LABELS[m].replace(' Reduction', ' change')}{', drag' if d else ''}"
            cells = [""] + [
                f"{_f(tab.change_pct[m][i])} ({PAPER_TABLE3_CHANGE[m][paper[i] - 1]:g})"
                for i in range(1, len(cols))
            ]
            rows.append([label, *cells])
    lines += _md(["", *cols], rows)
    lines += ["", f"![Table 3 as bars]({_figure(study, 'fig_configurations')})"]
    return lines


def _table4_section(study: Study) -> list[str]:
    tabs = {d: table(study, d) for d in study.drag}
    pens = [100.0 * c.penetration for c in study.cases]
    paper = dict(zip(PENETRATIONS_PCT[1:], range(len(PENETRATIONS_PCT) - 1), strict=True))
    lines = [f"## Table 4: market penetration (configuration E); {_reading(study)}", ""]
    lines.append(
        f"Seeds {', '.join(map(str, study.seeds))}; % change of the seed-mean against 0 % "
        "(negative = reduction). Ours first, the paper's (its Table 4) in brackets."
    )
    lines.append("")
    rows = []
    for m in MEASURES:
        for d, tab in tabs.items():
            if m != "fuel_l" and d:
                continue
            cells = []
            for i, p in enumerate(pens[1:], start=1):
                k = paper.get(p)
                ref = f" ({PAPER_TABLE4_CHANGE[m][k]:g})" if k is not None else ""
                cells.append(f"{_f(tab.change_pct[m][i])}{ref}")
            rows.append([f"{_SHORT[m]} %{', drag' if d else ''}", *cells])
    lines += _md(["", *(f"{p:g} %" for p in pens[1:])], rows)
    lines += ["", "Fitted lines over every seed's point (the paper's Figures 2-4):", ""]
    fit_rows = []
    for m in MEASURES:
        for d in study.drag:
            if m != "fuel_l" and d:
                continue
            fit = fit_line(*seed_changes(study, d, m))
            fit_rows.append(
                [
                    f"{_SHORT[m]}{', drag' if d else ''}",
                    _f(fit.slope_pct_per_100),
                    _f(fit.r2),
                    f"{PAPER_FITS[m][0]:g}",
                    f"{PAPER_FITS[m][1]:g}",
                ]
            )
    lines += _md(["measure", "slope (% per 100 % MPR)", "R^2", "paper slope", "paper R^2"],
                 fit_rows)  # fmt: skip
    for name, what in (("travel_time", "travel time"), ("delay", "delay"), ("fuel", "fuel")):
        lines += ["", f"![Change in {what} against penetration]({_figure(study, 'fig_' + name)})"]
    return lines


def _fits_section(studies: Sequence[Study]) -> list[str]:
    """Table 4's fitted slopes and R^2 of every lane reading beside the paper's."""
    header = ["measure"]
    for s in studies:
        header += [f"slope, {s.cav_lanes}", f"R^2, {s.cav_lanes}"]
    header += ["paper slope", "paper R^2"]
    rows = []
    for m in MEASURES:
        for d in (False, True):
            if (m != "fuel_l" and d) or any(d not in s.drag for s in studies):
                continue
            row = [f"{_SHORT[m]}{', drag' if d else ''}"]
            for s in studies:
                fit = fit_line(*seed_changes(s, d, m))
                row += [_f(fit.slope_pct_per_100), _f(fit.r2)]
            rows.append([*row, f"{PAPER_FITS[m][0]:g}", f"{PAPER_FITS[m][1]:g}"])
    return [
        "## Table 4's fitted lines: both lane readings and the paper",
        "",
        "Slopes in % per 100 % MPR over every seed's point (the paper's Figures 2-4).",
        "",
        *_md(header, rows),
    ]


def _joins_section(studies: Sequence[Study]) -> list[str]:
    """Per case: joins begun and closed per run, and the CAVs' share of time as followers."""
    lines = ["## Joins", "", "Per run (means over the seeds): joins begun, joins closed, and the "
             "share of CAV time spent as a platoon follower (`JoinBooks`)."]  # fmt: skip
    for s in studies:
        rows = []
        for i, case in enumerate(s.cases):
            runs = [r for r in s.runs if r.task.key[:2] == (s.drag[0], i)]
            if not runs or case.penetration == 0.0 or case.configuration == "none":
                continue
            rows.append(
                [
                    case.label,
                    f"{np.mean([r.join_attempts for r in runs]):,.0f}",
                    f"{np.mean([r.joins for r in runs]):,.0f}",
                    _f(100.0 * float(np.mean([r.follower_share for r in runs])), 1),
                ]
            )
        title = "Table 3" if s.kind == "table3" else "Table 4"
        lines += ["", f"{title}, {_reading(s)}:", ""]
        lines += _md(["case", "joins begun", "joins closed", "follower time (%)"], rows)
    return lines


def _calibration_section(numbers: dict[str, float], study: Study) -> list[str]:
    h = _health(study)
    base = table(study, False).means
    rows = [[_SHORT[m], _f(base[m][0], _digits(m)), f"{PAPER_BASELINE[m]:g}"] for m in MEASURES]
    rows.append(["delay / travel time (%)", _f(100.0 * base["delay_s"][0]
                 / base["travel_time_s"][0], 1), f"{100 * 520 / 986:.1f}"])  # fmt: skip
    rows.append(["mean trip (km)", _f(h["trip_km"], 2), "13.1"])
    return [
        "## The corridor without platooning (calibration)",
        "",
        f"Scenario `{Path(study.scenario).name}`, the no-platooning column of Table 3:",
        "",
        *_md(["", "ours", "paper"], rows),
    ]


def _health_section(studies: Sequence[Study]) -> list[str]:
    rows = []
    for s in studies:
        h = _health(s)
        rows.append(
            [
                f"{s.kind} ({s.cav_lanes})",
                f"{h['runs']:.0f}",
                f"{h['workers']:.0f}",
                f"{h['wall_s'] / 60.0:.1f}",
                f"{h['trips']:,.0f}",
                f"{h['collisions']:.0f}",
                f"{h['min_gap_m']:.2f}",
                f"{h['entry_wait_s']:.1f}",
                f"{h['left_over']:.0f}",
            ]
        )
    header = ["study", "simulations", "workers", "wall (min)", "trips", "collisions",
              "min bumper gap (m)", "mean entry wait (s)", "left at end"]  # fmt: skip
    return ["## Runs", "", *_md(header, rows)]


def build(
    table3: Study | None,
    table4: Study | None,
    sumo_md: str | None,
    discussion: str | None,
    table3d: Study | None = None,
    table4d: Study | None = None,
) -> str:
    """The results document: each table in the default lane reading, then with dedicated
    platooning lanes where that study is given."""
    numbers = values(table3, table4, table3d, table4d)
    lines = [
        "# Results: the paper's studies on our corridor",
        "",
        "Generated by `platoon report` from the outputs of `platoon study table3`, "
        "`platoon study table4` and `bench/sumo_compare.py`; do not edit by hand (the prose is "
        "`docs/discussion.md`).",
    ]
    if table3 is not None:
        lines += ["", *_calibration_section(numbers, table3)]
    for study in (table3, table3d):
        if study is not None:
            lines += ["", *_table3_section(study)]
    for study in (table4, table4d):
        if study is not None:
            lines += ["", *_table4_section(study)]
    sweeps = [s for s in (table4, table4d) if s is not None and len(s.cases) > 1]
    if len(sweeps) > 1:
        lines += ["", *_fits_section(sweeps)]
    studies = [s for s in (table3, table3d, table4, table4d) if s is not None]
    if studies:
        lines += ["", *_joins_section(studies)]
        lines += ["", *_health_section(studies)]
    if sumo_md is not None:
        lines += ["", "## SUMO side by side", "", sumo_md.strip()]
    if discussion is not None:
        lines += ["", fill(discussion, numbers).strip()]
    return "\n".join(lines) + "\n"


def _load(path: Path | None, default: Path) -> Study | None:
    where = path or default
    file = where / "study.json"
    if not file.exists():
        if path is not None:
            raise ReportError(f"{where}: no study.json (run `platoon study` with --out {where})")
        return None
    try:
        return load_study(file)
    except ValueError as exc:
        raise ReportError(str(exc)) from None


def main(argv: Sequence[str] | None = None, prog: str = "platoon report") -> int:
    """Write the results document; one line and exit 2 on bad input."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("--table3", type=Path, help=f"study folder (default {DEFAULT_TABLE3})")
    parser.add_argument("--table4", type=Path, help=f"study folder (default {DEFAULT_TABLE4})")
    parser.add_argument("--table3-dedicated", type=Path, metavar="DIR",
                        help=f"study folder (default {DEFAULT_TABLE3_DEDICATED})")  # fmt: skip
    parser.add_argument("--table4-dedicated", type=Path, metavar="DIR",
                        help=f"study folder (default {DEFAULT_TABLE4_DEDICATED})")  # fmt: skip
    parser.add_argument("--sumo", type=Path, nargs="+", metavar="DIR",
                        help=f"comparison folders (default {DEFAULT_SUMO})")  # fmt: skip
    parser.add_argument("--discussion", type=Path, default=DOCS / "discussion.md")
    parser.add_argument("--out", type=Path, default=DOCS / "results.md")
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        t3, t4 = _load(args.table3, DEFAULT_TABLE3), _load(args.table4, DEFAULT_TABLE4)
        t3d = _load(args.table3_dedicated, DEFAULT_TABLE3_DEDICATED)
        t4d = _load(args.table4_dedicated, DEFAULT_TABLE4_DEDICATED)
        if t3 is None and t4 is None:
            raise ReportError("no study to report: run `platoon study table3|table4` first")
        parts = []
        for folder in args.sumo or [DEFAULT_SUMO]:
            sumo_file = folder / "sumo_compare.md"
            if sumo_file.exists():
                parts.append(sumo_file.read_text(encoding="utf-8").strip())
            elif args.sumo is not None:
                raise ReportError(f"{sumo_file}: missing (bench/sumo_compare.py --out {folder})")
        sumo_md = "\n\n".join(parts) if parts else None
        try:
            discussion = args.discussion.read_text(encoding="utf-8")
        except OSError as exc:
            raise ReportError(f"{args.discussion}: {exc.strerror or exc}") from None
        text = build(t3, t4, sumo_md, discussion, t3d, t4d)
        figures_dir = args.out.parent / "figures"
        figures_dir.mkdir(parents=True, exist_ok=True)
        for study, folder in (
            (t3, args.table3 or DEFAULT_TABLE3),
            (t4, args.table4 or DEFAULT_TABLE4),
            (t3d, args.table3_dedicated or DEFAULT_TABLE3_DEDICATED),
            (t4d, args.table4_dedicated or DEFAULT_TABLE4_DEDICATED),
        ):
            if study is not None:
                for png in sorted(Path(folder).glob("fig_*.png")):
                    shutil.copy2(png, figures_dir / Path(_figure(study, png.stem)).name)
        partial = args.out.with_name(f".{args.out.name}.partial")
        partial.write_text(text, encoding="utf-8")
        partial.replace(args.out)
    except ReportError as exc:
        print(f"platoon: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(prog="python -m studies.report"))
