"""`platoon study check`: a few (configuration, seed) samples of a study run both as the study
runs them (embedded, `studies.runner.run_task`) and distributed in lockstep (`platoon run`:
world, coordinator and CAV nodes in processes over DDS), with their measures side by side.

The command line is in `studies.cli`; a sample agrees when every measure is equal to a relative
tolerance and neither run had a collision or a takeover.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import yaml

from platoon.engine import PAPER_CONFIGURATIONS, SimConfig
from platoon.errors import RunFailedError
from platoon.scenario import load, parse
from studies.cases import Case, Task, task_config
from studies.runner import run_task
from studies.study import RunResult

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


def sample_document(document: dict[str, Any], config: SimConfig) -> dict[str, Any]:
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
    if parse(doc) != config:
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
    from tools.run import RunRequest, execute

    document = yaml.safe_load(scenario.read_text(encoding="utf-8"))
    base = load(scenario)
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
        except RunFailedError as exc:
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
