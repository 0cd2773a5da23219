"""Benchmark: the engine's vehicle updates per second on a study corridor, embedded.

Run: ./dev exec python bench/study_corridor_speed.py
     [--scenario scenarios/corridor_study_10min.yaml] [--penetrations 0 50] [--study]
Configuration E at each market penetration (none at 0 %), the scenario's seed; prints the
vehicle updates per second and the wall time. Compare ratios measured in one run. `--study`
runs each as a study does (`studies.cases.task_config`: both fuels booked, no trajectories),
so on `scenarios/corridor_study.yaml` the wall time is one run of Table 3 or 4.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from platoon.engine import PAPER_CONFIGURATIONS, Simulation
from platoon.scenario import load


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/corridor_study_10min.yaml")
    parser.add_argument("--penetrations", type=float, nargs="+", default=[0.0, 50.0])
    parser.add_argument("--study", action="store_true", help="as a study runs it")
    args = parser.parse_args()
    base = load(args.scenario)
    for mpr in args.penetrations:
        share = mpr / 100.0
        config = replace(
            base, cav_share=share, policy=PAPER_CONFIGURATIONS["E" if share else "none"]
        )
        if args.study:  # as `studies.cases.task_config` does
            fuel = replace(config.model.fuel, drag_reduction=False)
            config = replace(
                config,
                model=replace(config.model, fuel=fuel),
                record_trajectories=False,
                book_both_fuels=True,
            )
        start = time.perf_counter()
        result = Simulation(config).run()
        wall_s = time.perf_counter() - start
        print(
            f"MPR {mpr:5.1f} %: {result.vehicle_updates / wall_s / 1e3:8,.0f} k updates/s, "
            f"{wall_s:6.1f} s, {result.trips.size} trips, {result.collisions} collisions"
        )


if __name__ == "__main__":
    main()
