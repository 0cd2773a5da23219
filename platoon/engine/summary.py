"""summary.json's measures and books of a run, the same in every mode."""

from __future__ import annotations

from typing import Any

import numpy as np

from platoon.engine.simulation import Simulation
from platoon.metrics import moe


def run_summary(sim: Simulation, wall_s: float) -> dict[str, Any]:
    """What every run reports: measures (eqs 15-18), collisions and the smallest gap, the
    string-stability notes, the radio's books and the degradations, the speed of the run."""
    config, result = sim.config, sim.result()
    simulated_s = result.steps * config.model.step_s
    return {
        "lane_changes": result.lane_changes,
        "joins": {
            "attempts": result.joins.attempts,
            "joined": result.joins.joined,
            "follower_share": round(result.joins.follower_share, 4)
            if result.joins.cav_s > 0
            else None,
        },
        "string_stability": sim.notes,
        "missed_exits": result.missed_exits,
        "seed": config.seed,
        "duration_s": config.duration_s,
        "step_s": config.model.step_s,
        "vehicles": int(result.trips.size),
        "on_road_at_end": result.on_road_at_end,
        "queued_at_end": result.queued_at_end,
        "collisions": result.collisions,
        "min_gap_m": result.min_gap_m,
        "moe": moe(result.trips),
        "wall_time_s": wall_s,
        "simulated_s": simulated_s,
        "real_time_factor": simulated_s / wall_s if wall_s > 0 else None,
        "vehicle_updates_per_s": result.vehicle_updates / wall_s if wall_s > 0 else None,
        **sim.v2x_summary(),
    }


def percentiles_ms(latency_ns: list[int]) -> dict[str, float] | None:
    """Median, p99 and max of latencies in ns, as ms (None for none)."""
    if not latency_ns:
        return None
    ms = np.asarray(latency_ns, dtype=np.float64) / 1e6
    return {
        "median": float(np.median(ms)),
        "p99": float(np.percentile(ms, 99)),
        "max": float(ms.max()),
        "samples": int(ms.size),
    }
