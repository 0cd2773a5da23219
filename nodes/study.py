"""`platoon study`: the paper's studies (`platoon.experiments`), and `platoon study check`, which
runs a few (configuration, seed) samples of a study both as the study runs them (embedded,
`experiments.run_task`) and distributed in lockstep (`platoon run`: world, coordinator and CAV
nodes in processes over DDS), and prints the measures side by side with their difference.

    platoon study check [--scenario S] [--samples E:1 none:2] [--cav-share 0.5] [--duration-s D]

Exit code 0 when every measure agrees (to --tolerance, relative) and no run had a collision or a
takeover, 1 otherwise, 2 on bad input.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import yaml

from platoon import experiments
from platoon.corridor_scenario import load_corridor, parse_corridor
from platoon.experiments import Case, RunResult, Task, run_task, task_config
from platoon.multilane import PAPER_CONFIGURATIONS, CorridorConfig
from platoon.scenario import ScenarioError

#: The measures compared: the study's three, then the trip count.
MEASURES = ("travel_time_s", "delay_s", "fuel_l", "vehicles")


@dataclass(frozen=True)
class Comparison:
    """One sample, embedded and distributed."""

    case: Case
    seed: int
    embedded: RunResult
    distributed: dict[str, Any]  #: the distributed run's summary.json

    def pairs(self) -> list[tuple[str, float, float]]:
        """(measure, embedded, distributed) for every measure."""
        everyone = self.distributed["moe"]["all"]
        return [(m, self.embedded.measure(m), float(everyone[m])) for m in MEASURES]

    def agrees(self, tolerance: float) -> bool:
        """Every measure equal to `tolerance` (relative), no collision, no takeover."""
        close = all(
            math.isclose(a, b, rel_tol=tolerance, abs_tol=tolerance) for _, a, b in self.pairs()
        )
        healthy = self.distributed["collisions"] == 0 and not self.distributed["takeovers"]
        return close and healthy and self.embedded.collisions == 0


def sample_document(document: dict[str, Any], config: CorridorConfig) -> dict[str, Any]:
    """The scenario document of a study run: `document` with the run's seed, penetration,
    configuration and drag switch (checked to parse to exactly `config`)."""
    doc = copy.deepcopy(document)
    doc["seed"] = config.seed
    doc["duration_s"] = config.duration_s
    doc.setdefault("demand", {})["cav_share"] = config.cav_share
    plat = {
        k: v
        for k, v in (doc.get("platooning") or {}).items()
        if k not in ("lanes", "per_link", "max_size")
    }
    names = [k for k, p in PAPER_CONFIGURATIONS.items() if p == config.policy]
    if not names:
        raise ValueError(f"policy {config.policy} is none of the paper's configurations")
    plat["configuration"] = names[0]
    doc["platooning"] = plat
    doc.setdefault("fuel", {})["drag_reduction"] = config.model.fuel.drag_reduction
    if parse_corridor(doc) != config:
        raise ValueError("the sample cannot be written as a scenario file")
    return doc


def check(
    scenario: Path,
    samples: Sequence[tuple[str, int]],
    cav_share: float,
    duration_s: float | None,
    cavs_per_process: int,
    out: Path,
) -> list[Comparison]:
    """Run every (configuration, seed) sample embedded and distributed."""
    from nodes.run import RunError, RunRequest, execute

    document = yaml.safe_load(scenario.read_text(encoding="utf-8"))
    base = load_corridor(scenario)
    if duration_s is not None:
        base = replace(base, duration_s=duration_s)
    results = []
    for configuration, seed in samples:
        case = Case(configuration, configuration, cav_share)
        task = Task(0, case, seed, False)
        (embedded,) = run_task(base, [task])
        doc = sample_document(document, task_config(base, task))
        name = f"{scenario.stem}_{configuration}_s{seed}"
        path = out / f"{name}.yaml"
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
        request = RunRequest(
            scenario=path,
            document=doc,
            mode="lockstep",
            out=out,
            cavs_per_process=cavs_per_process,
            render=False,
        )
        try:
            _, summary = execute(request)
        except RunError as exc:
            raise SystemExit(f"platoon: run failed: {exc}") from None
        results.append(Comparison(case, seed, embedded, summary))
    return results


def report(results: Sequence[Comparison], tolerance: float) -> str:
    """The measures side by side."""
    lines = [
        f"{'sample':<12} {'measure':<14} {'embedded':>14} {'distributed':>14} {'difference':>11}"
        f"  {'wall emb / dist (s)'}",
        "-" * 88,
    ]
    for r in results:
        label = f"{r.case.configuration}:{r.seed}"
        walls = f"{r.embedded.wall_s:.1f} / {r.distributed['wall_time_s']:.1f}"
        for k, (measure, a, b) in enumerate(r.pairs()):
            lines.append(
                f"{label if k == 0 else '':<12} {measure:<14} {a:>14.9g} {b:>14.9g} {b - a:>11.3g}"
                f"  {walls if k == 0 else ''}"
            )
        lines.append(
            f"{'':<12} collisions {r.embedded.collisions} / {r.distributed['collisions']}, "
            f"takeovers {len(r.distributed['takeovers'])}: "
            + ("agree" if r.agrees(tolerance) else "DIFFER")
        )
    return "\n".join(line.rstrip() for line in lines)


def _sample(text: str) -> tuple[str, int]:
    name, _, seed = text.partition(":")
    if name not in PAPER_CONFIGURATIONS or not seed.isdigit() or int(seed) < 1:
        raise argparse.ArgumentTypeError(
            f"must be CONFIGURATION:SEED with a configuration of "
            f"{'/'.join(PAPER_CONFIGURATIONS)} and a seed >= 1, got {text!r}"
        )
    return name, int(seed)


def main(argv: Sequence[str] | None = None) -> int:
    """`platoon study check ...`, or a study of `platoon.experiments`."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] != "check":
        return experiments.main(argv)
    parser = experiments._Parser(
        prog="platoon study check",
        description="Run study samples embedded (as the study does) and distributed (lockstep "
        "nodes over DDS on loopback) and compare their measures.",
    )
    parser.add_argument("--scenario", type=Path, default=experiments.QUICK_SCENARIO,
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
        args = parser.parse_args(argv[1:])
        if not 0.0 <= args.cav_share <= 1.0:
            raise experiments.UsageError("--cav-share: must be >= 0 and <= 1")
        if args.cavs_per_process < 1:
            raise experiments.UsageError("--cavs-per-process: must be >= 1")
        try:
            load_corridor(args.scenario)
        except ScenarioError as exc:
            raise experiments.UsageError(f"scenario {args.scenario}: {exc}") from None
    except experiments.UsageError as exc:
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
