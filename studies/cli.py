"""`platoon study`: the paper's studies, Table 3 (configurations A-E) and Table 4 (the
market-penetration sweep), and `platoon study check` (`studies.check`).

    platoon study table3|table4 [--quick] [--seeds N] [--first-seed K] [--out DIR]
                                [--scenario PATH] [--workers N] [--merge-with DIR]
                                [--penetrations 0,50,100] [--drag both|off|on] [--no-progress]
                                [--scheduler ADDRESS] [--cav-lanes free|dedicated|both]
    platoon study check [--scenario S] [--samples E:1 none:2] [--cav-share 0.5] [--duration-s D]

A study runs a corridor scenario (`scenarios/corridor_study.yaml`, or `corridor_quick.yaml` for
`--quick`) once per (case, seed) (`studies.runner`), in local processes or (`--scheduler`) on a
Dask distributed cluster with the same results, prints its Markdown and writes its tables, runs
and figures (`studies.outputs`). `check` exits 0 when every measure agrees (to --tolerance,
relative) and no run had a collision or a takeover, 1 otherwise; both exit 2 on bad input, with
one line `platoon: error: ...`.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from platoon.behaviour.lanechange.base import CAV_LANES
from platoon.engine import PAPER_CONFIGURATIONS, SimConfig
from platoon.errors import ScenarioError, UsageError
from platoon.scenario import load
from studies.cases import (
    DRAG_BOTH,
    PENETRATIONS_PCT,
    QUICK_PENETRATIONS_PCT,
    QUICK_SCENARIO,
    QUICK_SEEDS,
    ROOT,
    SEEDS_TABLE3,
    SEEDS_TABLE4,
    STUDY_SCENARIO,
)
from studies.check import check, report
from studies.outputs import markdown, write_outputs
from studies.runner import configuration_study, penetration_sweep
from studies.study import Study, load_study, merge_studies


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
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on the Dask distributed cluster at ADDRESS (tcp://HOST:PORT), whose "
                   "workers run this commit with this requirements.txt (default: local "
                   "processes)")  # fmt: skip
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
    p.add_argument("--cav-lanes", choices=(*CAV_LANES, "both"),
                   help="how CAVs treat the platooning lanes: free (the paper's reading: they "
                   "choose lanes as everyone does and platoon while there), dedicated (they "
                   "keep to them), or both (one study each; the dedicated one's outputs in "
                   "OUT_dedicated); default the scenario's lane_change.cav_lanes")  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    return p


def _sample(text: str) -> tuple[str, int]:
    name, _, seed = text.partition(":")
    if name not in PAPER_CONFIGURATIONS or not seed.isdigit() or int(seed) < 1:
        raise argparse.ArgumentTypeError(
            f"must be CONFIGURATION:SEED with a configuration of "
            f"{'/'.join(PAPER_CONFIGURATIONS)} and a seed >= 1, got {text!r}"
        )
    return name, int(seed)


def study_main(argv: Sequence[str], prog: str = "platoon study") -> int:
    """Run a study (once per lane reading with `--cav-lanes both`) and write its outputs;
    prints the Markdown and the output folder of each."""
    try:
        args = build_parser(prog).parse_args(list(argv))
        scenario = args.scenario or (QUICK_SCENARIO if args.quick else STUDY_SCENARIO)
        try:
            base = load(scenario)
        except ScenarioError as exc:
            raise UsageError(f"scenario {scenario}: {exc}") from None
        if args.penetrations is not None and args.study != "table4":
            raise UsageError("--penetrations: only for table4")
        if args.scheduler is not None and args.workers is not None:
            raise UsageError("--workers: not with --scheduler (the cluster's workers run it)")
        readings = [base.lane_change.cav_lanes] if args.cav_lanes is None else [args.cav_lanes]
        if args.cav_lanes == "both":
            if args.merge_with is not None:
                raise UsageError("--merge-with: not with --cav-lanes both (merge each reading)")
            readings = list(CAV_LANES)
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
        runs = []
        for reading in readings:
            suffix = "_dedicated" if reading == "dedicated" else ""
            if args.out is not None:  # with both readings, the variant's folder beside it
                out = (
                    Path(args.out)
                    if len(readings) == 1 or not suffix
                    else Path(f"{args.out}{suffix}")
                )
            else:
                quick = "_quick" if args.quick else ""
                out = ROOT / "recordings" / "studies" / f"{args.study}{suffix}{quick}"
            try:  # before a long study, not after it
                out.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise UsageError(f"--out {out}: cannot create: {exc.strerror or exc}") from None
            lanes = replace(base.lane_change, cav_lanes=reading)
            runs.append((replace(base, lane_change=lanes), out))
        studies = []
        for config, out in runs:
            study = _one_study(args, scenario, config, seeds, drag)
            if earlier is not None:
                try:
                    study = merge_studies(earlier, study)
                except ValueError as exc:
                    raise UsageError(f"--merge-with {args.merge_with}: {exc}") from None
            try:
                write_outputs(study, out)
            except OSError as exc:
                raise UsageError(f"--out {out}: cannot write: {exc.strerror or exc}") from None
            studies.append((study, out))
    except UsageError as exc:
        print(f"platoon: error: {exc}", file=sys.stderr)
        return 2
    for study, out in studies:
        print(markdown(study))
        print(f"outputs: {out}")
    return 0


def _one_study(
    args: argparse.Namespace,
    scenario: Path,
    base: SimConfig,
    seeds: tuple[int, ...],
    drag: tuple[bool, ...],
) -> Study:
    """The study the arguments ask for, on `base` (one lane reading)."""
    progress = not args.no_progress
    if args.study == "table3":
        return configuration_study(
            scenario,
            seeds,
            drag,
            workers=args.workers,
            progress=progress,
            base=base,
            scheduler=args.scheduler,
        )
    pens = args.penetrations or (QUICK_PENETRATIONS_PCT if args.quick else PENETRATIONS_PCT)
    return penetration_sweep(
        scenario,
        pens,
        seeds,
        "E",
        drag,
        workers=args.workers,
        progress=progress,
        base=base,
        scheduler=args.scheduler,
    )


def check_main(argv: Sequence[str]) -> int:
    """`platoon study check ...` (the arguments after `check`): run the samples and compare."""
    parser = _Parser(
        prog="platoon study check",
        description="Run study samples embedded (as the study does) and distributed (lockstep "
        "nodes over DDS on loopback) and compare their measures.",
    )
    parser.add_argument("--scenario", type=Path, default=QUICK_SCENARIO,
                        help="corridor scenario (default: the quick profile's)")  # fmt: skip
    parser.add_argument("--samples", type=_sample, nargs="+", default=[("E", 1), ("none", 1)],
                        help="CONFIGURATION:SEED pairs (default E:1 none:1)")  # fmt: skip
    parser.add_argument("--cav-share", type=float, default=0.5, help="market penetration, 0..1")
    parser.add_argument("--duration-s", type=float, help="override the scenario's duration, s")
    parser.add_argument("--cavs-per-process", type=int, default=10,
                        help="CAV nodes per process (default 10)")  # fmt: skip
    parser.add_argument("--tolerance", type=float, default=1e-9,
                        help="relative difference allowed (default 1e-9)")  # fmt: skip
    parser.add_argument("--out", type=Path, help="keep the runs here (default: a temporary dir)")
    parser.add_argument("--json", type=Path, help="also write the comparison as JSON here")
    try:
        args = parser.parse_args(list(argv))
        if not 0.0 <= args.cav_share <= 1.0:
            raise UsageError("--cav-share: must be >= 0 and <= 1")
        if args.cavs_per_process < 1:
            raise UsageError("--cavs-per-process: must be >= 1")
        try:
            load(args.scenario)
        except ScenarioError as exc:
            raise UsageError(f"scenario {args.scenario}: {exc}") from None
    except UsageError as exc:
        print(f"platoon: error: {exc}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="platoon-check-") as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        results = check(
            args.scenario,
            args.samples,
            args.cav_share,
            args.duration_s,
            args.cavs_per_process,
            out,
        )
    print(report(results, args.tolerance))
    if args.json is not None:
        rows = [
            {
                "configuration": r.case.configuration,
                "seed": r.seed,
                "agree": r.agrees(args.tolerance),
                "measures": {m: {"embedded": a, "distributed": b} for m, a, b in r.pairs()},
                "wall_s": {
                    "embedded": r.embedded.wall_s,
                    "distributed": r.distributed["wall_time_s"],
                },
            }
            for r in results
        ]
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0 if all(r.agrees(args.tolerance) for r in results) else 1


def main(argv: Sequence[str] | None = None, prog: str = "platoon study") -> int:
    """`platoon study check ...`, or a study (`study_main`)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] != "check":
        return study_main(argv, prog)
    return check_main(argv[1:])
