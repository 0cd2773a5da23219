"""Where the fuel goes: one corridor run's fuel (drag reduction off), vehicle time and distance
split by vehicle class and platoon role, and the fuel of the acceleration (P > 0 above cruise).

    ./dev exec python bench/corridor_fuel_split.py scenarios/corridor_study.yaml --config none E
        [--mpr 0.5] [--seed 1] [--cav-lanes free|dedicated]

Splits: HUMAN, CAV outside platoons, platoon LEADER, FOLLOWER, JOINING (catching up); per group
L, veh-h, veh-km, L/100 km, mean speed and mean |accel|, and the fuel share burnt while
accelerating at > 0.5 m/s^2.

Findings on the calibrated corridor_study.yaml, seed 1, 50 % MPR (drag reduction off), before
the throttle level a(gamma) (`Vehicle.throttle`) and the join reach (`formation.join_reach_m`),
which these figures motivated:

    none: travel 744.9 s, delay 310.5 s, fuel 0.9394 l (7.79 l/100 km at 58 km/h for everyone)
    E:    travel 548.7 s (-26 %), delay 114.3 s (-63 %), fuel 0.9733 l (+3.6 %; drag on +2.7 %)
      humans      0.933 l/veh (-0.7 %), 7.73 l/100 km at 69 km/h
      CAVs        1.014 l/veh (+8.0 %), 8.40 l/100 km
        leaders   6.42 l/100 km at 97 km/h, followers 6.42 at 97 km/h (steady 100 km/h: 6.1)
        joining   42.8 l/100 km: 11.5 % of all fuel over 2.2 % of all distance (4.4 % of CAVs),
                  |a| 1.6, 94 % of it burnt at a > 0.5 m/s^2 (eq 13 saturates at a_max for any
                  spacing error above a few metres, models.md s5: lambda e / h; per-link
                  platoons, B/D/E, break at every 500 m link end and rejoin)
        free CAVs 18.2 l/100 km at 38 km/h (ramp entries and lane-policy moves, accelerating)
(before the calibration, on the uncongested corridor: E +7.1 % fuel at -8.1 % travel time.)
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from dataclasses import replace

import numpy as np

from platoon.behaviour.planner import integrate
from platoon.engine import PAPER_CONFIGURATIONS, Simulation
from platoon.model.fuel import engine_power_kw, fuel_rate_lps
from platoon.road.traffic import Neighbours
from platoon.scenario import load
from platoon.types import Role, VehicleClass

GROUPS = ("human", "cav_free", "leader", "follower", "joining")


class Split(Simulation):
    def __init__(self, *a: object, **k: object) -> None:
        super().__init__(*a, **k)  # type: ignore[arg-type]
        self.acc: dict[str, np.ndarray] = defaultdict(lambda: np.zeros(5))

    def finish_step(self, nb: Neighbours, accel_mps2: np.ndarray) -> None:
        s, m = self._v, self.model
        dt = m.step_s
        _, v_new, a_eff = integrate(s["position_m"], s["speed_mps"], accel_mps2, dt)
        v = s["speed_mps"]
        rate = fuel_rate_lps(engine_power_kw(v, a_eff, m.vehicle, m.road), m.fuel)
        role, cls = s["role"], s["vehicle_class"]
        group = np.where(
            cls == VehicleClass.HUMAN,
            0,
            np.select(
                [role == Role.LEADER, role == Role.FOLLOWER, role == Role.JOINING], [2, 3, 4], 1
            ),
        )
        hard = a_eff > 0.5
        for g, name in enumerate(GROUPS):
            sel = group == g
            self.acc[name] += (
                float(rate[sel].sum() * dt),
                float(sel.sum() * dt),
                float((0.5 * (v + v_new))[sel].sum() * dt),
                float(np.abs(a_eff[sel]).sum() * dt),
                float(rate[sel & hard].sum() * dt),
            )
        super().finish_step(nb, accel_mps2)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("scenario")
    p.add_argument("--config", nargs="+", default=["none", "E"])
    p.add_argument("--mpr", type=float, default=None)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--cav-lanes", choices=("free", "dedicated"), help="the lane reading")
    args = p.parse_args()
    base = load(args.scenario)
    if args.cav_lanes is not None:
        base = replace(base, lane_change=replace(base.lane_change, cav_lanes=args.cav_lanes))
    for name in args.config:
        cfg = replace(
            base, seed=args.seed, policy=PAPER_CONFIGURATIONS[name], book_both_fuels=True
        )
        if args.mpr is not None:
            cfg = replace(cfg, cav_share=args.mpr)
        t0 = time.perf_counter()
        sim = Split(cfg)
        r = sim.run()
        tr = r.trips
        print(
            f"== {name} seed {args.seed} MPR {cfg.cav_share:.2f}: travel "
            f"{tr['travel_time_s'].mean():.1f} s delay {tr['delay_s'].mean():.1f} s fuel "
            f"{tr['fuel_l'].mean():.4f} l (drag on {tr['fuel_drag_on_l'].mean():.4f}) "
            f"n {tr.size} lane changes {r.lane_changes} wall {time.perf_counter() - t0:.0f} s"
        )
        for cl in (VehicleClass.HUMAN, VehicleClass.CAV):
            sel = tr["vehicle_class"] == cl
            if sel.any():
                print(
                    f"   trips {cl.name:5s}: n {sel.sum():5d} fuel {tr['fuel_l'][sel].mean():.4f}"
                    f" l, {100 * tr['fuel_l'][sel].sum() / tr['distance_m'][sel].sum() * 1e3:.3f}"
                    f" l/100km, travel {tr['travel_time_s'][sel].mean():.1f} s"
                )
        tot = sum(a[0] for a in sim.acc.values())
        print("   group       L    share  veh-h   veh-km  l/100km  v_kmh  |a|   L@a>0.5")
        for g in GROUPS:
            f, t, d, aa, hard = sim.acc[g]
            if t == 0:
                continue
            print(
                f"   {g:9s} {f:7.0f} {100 * f / tot:5.1f}% {t / 3600:7.1f} {d / 1e3:8.0f} "
                f"{100 * f / (d / 1e3):7.3f} {d / t * 3.6:6.1f} {aa / t:5.3f} "
                f"{100 * hard / f:5.1f}%"
            )


if __name__ == "__main__":
    main()
