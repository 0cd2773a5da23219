"""Calibration figures of a corridor scenario: per seed, one run per configuration.

    ./dev exec python bench/corridor_calibration.py scenarios/corridor_study.yaml --seeds 1 2 3
    ./dev exec python bench/corridor_calibration.py scenarios/corridor_quick.yaml --config none E

Prints mean travel time, delay (and its share of travel time), fuel, trip length, entry wait,
vehicles, collisions and the run's wall time.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from platoon.engine import PAPER_CONFIGURATIONS, Simulation
from platoon.scenario import load


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("scenario")
    p.add_argument("--seeds", type=int, nargs="+", default=[1])
    p.add_argument("--config", nargs="+", default=["none"])
    p.add_argument("--mpr", type=float, default=None, help="CAV share 0..1 (default: scenario's)")
    p.add_argument("--duration", type=float, default=None)
    args = p.parse_args()
    base = load(args.scenario)
    if args.duration is not None:
        base = replace(base, duration_s=args.duration)
    print(
        "config seed  travel_s delay_s delay%  fuel_l  trip_km wait_s  n  queued onroad coll"
        "  lc  wall_s"
    )
    for name in args.config:
        for seed in args.seeds:
            cfg = replace(base, seed=seed, policy=PAPER_CONFIGURATIONS[name])
            if args.mpr is not None:
                cfg = replace(cfg, cav_share=args.mpr)
            t0 = time.perf_counter()
            sim = Simulation(cfg)
            r = sim.run()
            wall = time.perf_counter() - t0
            tr = r.trips
            tt, dl = tr["travel_time_s"].mean(), tr["delay_s"].mean()
            print(
                f"{name:6s} {seed:4d} {tt:9.1f} {dl:7.1f} {100 * dl / tt:5.1f} "
                f"{tr['fuel_l'].mean():7.4f} {tr['distance_m'].mean() / 1e3:7.2f} "
                f"{tr['entry_wait_s'].mean():6.1f} {tr.size:6d} {r.queued_at_end:4d} "
                f"{r.on_road_at_end:4d} {r.collisions:3d} {r.lane_changes:6d} {wall:6.1f} "
                f"(yields {sim.merge_model.yields}, t_end {sim.time_s:.0f} s, "
                f"max wait {np.max(tr['entry_wait_s']):.0f} s)",
                flush=True,
            )


if __name__ == "__main__":
    main()
