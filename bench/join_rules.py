"""Benchmark: the join rule's options on a corridor, the paper's rule (the default) and the
project's earlier one.

Run: ./dev exec python bench/join_rules.py [--scenario scenarios/corridor_study_10min.yaml]
     [--penetrations 50 100]
Configuration E at each market penetration; prints joins begun and closed, the CAVs' share of
time as followers, travel time and fuel (all vehicles) for `join_reach_check: false,
join_retry_s: .inf` (the paper's "else it leads", the default) and `true, 6.5` (the earlier
rule).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

from platoon.engine import PAPER_CONFIGURATIONS, Simulation
from platoon.metrics import moe
from platoon.scenario import load

RULES = {
    "paper": {"join_reach_check": False, "join_retry_s": math.inf},
    "reach+retry": {"join_reach_check": True, "join_retry_s": 6.5},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/corridor_study_10min.yaml")
    parser.add_argument("--penetrations", type=float, nargs="+", default=[50.0, 100.0])
    args = parser.parse_args()
    base = load(args.scenario)
    for mpr in args.penetrations:
        for name, options in RULES.items():
            rules = replace(base.model.platooning, **options)
            config = replace(
                base,
                model=replace(base.model, platooning=rules),
                cav_share=mpr / 100.0,
                policy=PAPER_CONFIGURATIONS["E"],
            )
            result = Simulation(config).run()
            everyone, joins = moe(result.trips)["all"], result.joins
            print(
                f"MPR {mpr:5.1f} % {name:11}: joins begun {joins.attempts:6d}, closed"
                f" {joins.joined:6d}, following {100 * joins.follower_share:5.1f} % of CAV"
                f" time, travel {everyone['travel_time_s']:6.1f} s, fuel"
                f" {everyone['fuel_l']:.4f} l, {result.collisions} collisions",
                flush=True,
            )


if __name__ == "__main__":
    main()
