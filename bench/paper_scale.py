"""Benchmark: a paper-scale run, embedded: corridors side by side, every one simulated in full.

Run: ./dev exec python bench/paper_scale.py [--scenario scenarios/paper_scale.yaml]
     [--copies 8] [--workers 2] [--demand-s 3600]
The paper's network: about 123 km of freeway, 144,000 trips in one hour (p. 6). Here `--copies`
corridors of the scenario (8 x 15 km of 5 lanes by default), seeds 1..N, each one embedded run
in a fresh worker process; prints each corridor's trips, wall time and peak memory, and the
totals: trips, freeway km, vehicle updates, wall time of the whole, the largest peak RSS of a
process and their sum (what N processes at once would need).
"""

from __future__ import annotations

import argparse
import resource
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

from platoon.engine import Simulation
from platoon.scenario import load


@dataclass(frozen=True)
class Corridor:
    seed: int
    trips: int
    vehicle_km: float
    updates: int
    collisions: int
    missed_exits: int
    left_over: int
    wall_s: float
    peak_rss_mb: float


def run_one(scenario: str, seed: int, demand_s: float) -> Corridor:
    """One corridor in full, in this (fresh) process."""
    config = replace(load(scenario), seed=seed, demand_until_s=demand_s)
    started = time.perf_counter()
    result = Simulation(config).run()
    wall_s = time.perf_counter() - started
    trips = result.trips
    return Corridor(
        seed=seed,
        trips=int(trips.size),
        vehicle_km=float(trips["distance_m"].sum()) / 1000.0,
        updates=result.vehicle_updates,
        collisions=result.collisions,
        missed_exits=int(trips["missed_exit"].sum()),
        left_over=result.on_road_at_end + result.queued_at_end,
        wall_s=wall_s,
        peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/paper_scale.yaml")
    parser.add_argument("--copies", type=int, default=8)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--demand-s", type=float, default=3600.0, help="demand duration, s")
    args = parser.parse_args()
    config = load(args.scenario)
    km = config.corridor.length_m / 1000.0
    started = time.perf_counter()
    with ProcessPoolExecutor(args.workers, max_tasks_per_child=1) as pool:
        futures = [
            pool.submit(run_one, args.scenario, seed, args.demand_s)
            for seed in range(1, args.copies + 1)
        ]
        runs = [f.result() for f in futures]
    wall_s = time.perf_counter() - started
    print("| seed | trips | vehicle-km | wall (s) | peak RSS (MB) | collisions | left over |")
    print("|---|---|---|---|---|---|---|")
    for r in runs:
        print(f"| {r.seed} | {r.trips:,} | {r.vehicle_km:,.0f} | {r.wall_s:.0f} | "
              f"{r.peak_rss_mb:.0f} | {r.collisions} | {r.left_over} |")  # fmt: skip
    trips = sum(r.trips for r in runs)
    updates = sum(r.updates for r in runs)
    print(
        f"\n{args.copies} corridors x {km:g} km = {args.copies * km:g} km of "
        f"{config.corridor.lanes}-lane freeway, {args.demand_s:g} s of demand: {trips:,} trips "
        f"({sum(r.vehicle_km for r in runs):,.0f} vehicle-km), {updates / 1e6:,.0f} M vehicle "
        f"updates, {sum(r.collisions for r in runs)} collisions, "
        f"{sum(r.missed_exits for r in runs)} missed exits; wall {wall_s / 60.0:.1f} min on "
        f"{args.workers} workers ({sum(r.wall_s for r in runs) / 60.0:.1f} min of runs); peak "
        f"RSS {max(r.peak_rss_mb for r in runs):.0f} MB per process, "
        f"{sum(r.peak_rss_mb for r in runs):,.0f} MB for all at once"
    )


if __name__ == "__main__":
    main()
