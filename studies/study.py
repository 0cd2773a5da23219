"""What a study gives: every run's measures (`RunResult`), the study (`Study`) and its JSON file.

`save_study` writes the whole study as `study.json` and `load_study` reads it back, so reports
are made without re-running; `merge_studies` joins two runs of one study on different seeds.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from studies.cases import Case, Task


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
    join_attempts: int = 0  #: joins begun (`JoinBooks`; 0 in studies saved before they existed)
    joins: int = 0  #: joins that closed
    follower_share: float = 0.0  #: share of CAV time spent as a platoon follower
    wall_s: float = field(default=0.0, compare=False)  #: the run's wall time (not a result)

    def measure(self, name: str) -> float:
        """One of MEASURES by name."""
        return float(getattr(self, name))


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
    #: how its CAVs treat the platooning lanes (`LaneChange.cav_lanes`: "free", the paper's
    #: reading, or "dedicated")
    cav_lanes: str = "free"

    def run_of(self, case_index: int, seed: int, drag: bool) -> RunResult:
        """The run of one case, seed and drag switch."""
        for r in self.runs:
            if r.task.key == (drag, case_index, seed):
                return r
        raise KeyError((case_index, seed, drag))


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
                     tuple(runs), d["workers"], d["wall_s"],
                     str(d.get("cav_lanes", "free")))  # fmt: skip
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a study written by `platoon study` ({exc})") from None


def merge_studies(a: Study, b: Study) -> Study:
    """One study from two runs of the same study on different seeds (ValueError otherwise)."""
    if (a.kind, a.cases, a.drag, Path(a.scenario).name, a.cav_lanes) != (
        b.kind, b.cases, b.drag, Path(b.scenario).name, b.cav_lanes
    ):  # fmt: skip
        raise ValueError(
            "not the same study (kind, cases, drag switches, scenario and lane reading must match)"
        )
    if set(a.seeds) & set(b.seeds):
        raise ValueError(f"seeds overlap: {sorted(set(a.seeds) & set(b.seeds))}")
    return replace(
        a,
        seeds=tuple(sorted(a.seeds + b.seeds)),
        runs=tuple(sorted(a.runs + b.runs, key=lambda r: r.task.key)),
        workers=max(a.workers, b.workers),
        wall_s=a.wall_s + b.wall_s,
    )
