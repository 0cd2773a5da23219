"""What a study runs: its cases and tasks, the defaults of Tables 3 and 4, and the paper's numbers.

A case is a platooning configuration of the paper's Table 2 (`none`, A-E, at the scenario's
market penetration) or a market penetration under configuration E; a task is one (case, seed,
drag switch), and `task_config` turns it into the run's `SimConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from platoon.engine import PAPER_CONFIGURATIONS, SimConfig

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
#: a study's lane reading (`LaneChange.cav_lanes`), as its outputs name it
LANE_READING = {
    "free": "CAVs choose lanes freely and platoon on the platooning lanes (the paper's reading)",
    "dedicated": "CAVs keep to the platooning lanes (dedicated lanes)",
}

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


def task_config(base: SimConfig, task: Task) -> SimConfig:
    """The run of a (case, seed) on the base scenario (drag off: one run books both fuels)."""
    model = replace(base.model, fuel=replace(base.model.fuel, drag_reduction=False))
    return replace(
        base,
        model=model,
        seed=task.seed,
        cav_share=task.case.penetration,
        policy=PAPER_CONFIGURATIONS[task.case.configuration],
        record_trajectories=False,
        book_both_fuels=True,
    )
