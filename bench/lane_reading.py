"""Benchmark: where CAVs drive and whom they can platoon with, under each lane reading.

Run: ./dev exec python bench/lane_reading.py [--scenario scenarios/corridor_study_10min.yaml]
     [--penetrations 50 100] [--every-s 1]
Configuration E at each market penetration, `lane_change.cav_lanes` free (the paper's reading)
and dedicated; sampled every `--every-s` of sim time: the CAVs' share of time on the platooning
lanes, the share there with a CAV just ahead within the join range (who could join it), and as
a platoon follower; the run's joins begun and closed, travel time and fuel of all vehicles.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from platoon.engine import PAPER_CONFIGURATIONS, Simulation
from platoon.metrics import moe
from platoon.scenario import load
from platoon.types import Role, VehicleClass


def shares(sim: Simulation) -> tuple[int, int, int, int]:
    """CAVs on the road, on the platooning lanes, with a CAV just ahead in join range there,
    and platoon followers, at this step (the table is in (lane, position) order)."""
    s = sim.vehicles
    cav = s["vehicle_class"] == VehicleClass.CAV
    lane, x = s["lane"], s["position_m"]
    on = cav & np.isin(lane, sim.platoon_lanes)
    ahead_cav = np.zeros(cav.size, bool)
    same = lane[1:] == lane[:-1]  # the next row is the vehicle ahead in the same lane
    near = x[1:] - x[:-1] <= sim.model.platooning.join_range_m
    ahead_cav[:-1] = same & near & cav[1:]
    follower = cav & (s["role"] == Role.FOLLOWER)
    return int(cav.sum()), int(on.sum()), int((on & ahead_cav).sum()), int(follower.sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/corridor_study_10min.yaml")
    parser.add_argument("--penetrations", type=float, nargs="+", default=[50.0, 100.0])
    parser.add_argument("--every-s", type=float, default=1.0)
    args = parser.parse_args()
    base = load(args.scenario)
    every = max(1, round(args.every_s / base.model.step_s))
    for mpr in args.penetrations:
        for reading in ("free", "dedicated"):
            config = replace(
                base,
                cav_share=mpr / 100.0,
                policy=PAPER_CONFIGURATIONS["E"],
                lane_change=replace(base.lane_change, cav_lanes=reading),
            )
            sim = Simulation(config)
            totals = np.zeros(4, np.int64)
            while not sim.done:
                sim.step()
                if sim.step_index % every == 0:
                    totals += shares(sim)
            result = sim.result()
            everyone, joins = moe(result.trips)["all"], result.joins
            on, behind, following = 100.0 * totals[1:] / max(int(totals[0]), 1)
            print(
                f"MPR {mpr:5.1f} % {reading:9}: CAV time on the platooning lanes {on:5.1f} %,"
                f" there behind a CAV in join range {behind:5.1f} %, following {following:5.1f}"
                f" %; joins begun {joins.attempts:6d}, closed {joins.joined:6d}; travel "
                f"{everyone['travel_time_s']:6.1f} s, fuel {everyone['fuel_l']:.4f} l, "
                f"{result.collisions} collisions",
                flush=True,
            )


if __name__ == "__main__":
    main()
