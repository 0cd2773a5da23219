"""The engine: one simulation for every road, its configuration and what it books.

`SimConfig` (`config`) describes a run; `Simulation` (`simulation`, with `entry` for the demand
side) steps it; `booking` holds the trip and trajectory records and the result.
"""

from platoon.engine.booking import TRAJECTORY_DTYPE, TRIP_DTYPE, ReportedState, Result
from platoon.engine.config import (
    PAPER_CONFIGURATIONS,
    Demand,
    Fleet,
    Incident,
    LanePolicy,
    Overrides,
    PlatoonPolicy,
    SimConfig,
    V2x,
    announced,
    single_lane,
)
from platoon.engine.simulation import Simulation, planned_cav_ids

__all__ = [
    "PAPER_CONFIGURATIONS",
    "TRAJECTORY_DTYPE",
    "TRIP_DTYPE",
    "Demand",
    "Fleet",
    "Incident",
    "LanePolicy",
    "Overrides",
    "PlatoonPolicy",
    "ReportedState",
    "Result",
    "SimConfig",
    "Simulation",
    "V2x",
    "announced",
    "planned_cav_ids",
    "single_lane",
]
