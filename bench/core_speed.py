"""Benchmark: vehicle updates per second of the embedded engine at 100, 1,000 and 10,000 vehicles.

Run: ./dev exec python bench/core_speed.py [--seconds 3]
A road long enough that nobody leaves holds N vehicles (half CAVs, in platoons where they meet)
at 60 km/h and 30 m spacing; the engine steps them for a fixed wall-time budget per size and the
figure is vehicles x steps / wall seconds. Ratios between sizes, measured in one run, are what
matter on a shared machine.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from platoon.engine import Demand, Simulation, single_lane
from platoon.model.params import kmh


def measure(n: int, budget_s: float, seed: int = 1) -> tuple[float, int]:
    """Vehicle updates per second with `n` vehicles on the road, and the steps taken."""
    spacing_m = 30.0
    config = single_lane(
        road_length_m=n * spacing_m + 1e6, duration_s=1e6, demand=Demand(flow_vph=0.0), seed=seed
    )
    sim = Simulation(config)
    rng = np.random.default_rng(seed)
    x = (n - 1 - np.arange(n)) * spacing_m
    sim.add_vehicles(x, kmh(60), (rng.random(n) < 0.5).astype(np.int64))
    for _ in range(20):  # warm-up: formation settles, caches are hot
        sim.step()
    steps, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < budget_s:
        sim.step()
        steps += 1
    assert sim.collisions == 0
    return n * steps / elapsed, steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="wall-time budget per size")
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 1_000, 10_000])
    args = parser.parse_args()
    print(f"{'vehicles':>9} {'steps':>7} {'updates/s':>12} {'us/step':>9}")
    for n in args.sizes:
        ups, steps = measure(n, args.seconds)
        print(f"{n:>9,} {steps:>7} {ups:>12,.0f} {1e6 * n / ups:>9.0f}")


if __name__ == "__main__":
    main()
