"""Benchmark: vehicle updates per second of the multi-lane engine on a 13 km, 4-lane corridor.

Run: ./dev exec python bench/corridor_speed.py [--seconds 10] [--vehicles 1000] [--config E]
26 links of 500 m, 4 lanes, three on-ramps and three off-ramps; `--vehicles` are placed evenly
over the lanes at 90 km/h (half CAVs), and OD demand at the start and on the ramps keeps about
as many on the road. After a warm-up the engine steps for a fixed wall-time budget; the figure is
vehicles x steps / wall seconds (shared machine: one run is noisy).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from platoon.engine import PAPER_CONFIGURATIONS, SimConfig, Simulation
from platoon.model.params import kmh
from platoon.road.corridor import Corridor, OdFlow, OffRamp, OnRamp


def build(vehicles: int, config: str, seed: int = 1) -> Simulation:
    """The corridor with `vehicles` placed on it and demand to keep it about as full."""
    corridor = Corridor(
        link_lengths_m=(500.0,) * 26,
        lanes=4,
        on_ramps=(OnRamp("on4", 4), OnRamp("on12", 12), OnRamp("on20", 20)),
        off_ramps=(OffRamp("off8", 8), OffRamp("off16", 16), OffRamp("off22", 22)),
    )
    speed_mps = kmh(90.0)
    # Flow that sustains the density: q = k v (veh/s), most of it through, some via the ramps.
    q_vph = vehicles / corridor.length_m * speed_mps * 3600.0
    od = (
        OdFlow("start", "end", 0.7 * q_vph),
        OdFlow("start", "off8", 0.1 * q_vph),
        OdFlow("start", "off16", 0.1 * q_vph),
        OdFlow("on4", "end", 0.05 * q_vph),
        OdFlow("on12", "off22", 0.05 * q_vph),
        OdFlow("on20", "end", 0.05 * q_vph),
    )
    sim = Simulation(
        SimConfig(
            corridor=corridor,
            od=od,
            cav_share=0.5,
            duration_s=1.0e5,
            demand_until_s=1.0e4,
            seed=seed,
            policy=PAPER_CONFIGURATIONS[config],
        )
    )
    per_lane = vehicles // corridor.lanes
    spacing_m = (corridor.length_m - 200.0) / per_lane
    rng = np.random.default_rng(seed)
    for lane in range(corridor.lanes):
        x = 100.0 + np.arange(per_lane) * spacing_m + lane * spacing_m / corridor.lanes
        sim.add_vehicles(x, speed_mps, (rng.random(per_lane) < 0.5).astype(np.int64), lane=lane)
    return sim


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="wall-time budget")
    parser.add_argument("--vehicles", type=int, default=1000)
    parser.add_argument("--config", default="E", choices=sorted(PAPER_CONFIGURATIONS))
    args = parser.parse_args()
    sim = build(args.vehicles, args.config)
    for _ in range(50):  # warm-up: formation settles, caches are hot
        sim.step()
    updates0, steps, start = sim.result().vehicle_updates, 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < args.seconds:
        sim.step()
        steps += 1
    result = sim.result()
    updates = result.vehicle_updates - updates0
    assert result.collisions == 0
    print(
        f"config {args.config}: {steps} steps, {updates / steps:,.0f} vehicles on the road on "
        f"average, {updates / elapsed:,.0f} vehicle updates/s, "
        f"{1e3 * elapsed / steps:.2f} ms/step, {result.lane_changes} lane changes, "
        f"min gap {result.min_gap_m:.2f} m"
    )


if __name__ == "__main__":
    main()
