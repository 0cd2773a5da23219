"""Demand: the run's whole list of arrivals, drawn from the OD table by one seeded RNG.

Vehicle ids are 1, 2, ... in arrival order, so a launcher knows up front which ids are CAVs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from platoon.road.corridor import Corridor, FloatArray, IntArray, OdFlow


@dataclass(frozen=True)
class Arrivals:
    """The run's whole demand, in arrival order (vehicle ids 1, 2, ... follow this order)."""

    time_s: FloatArray
    origin: IntArray
    destination: IntArray
    vehicle_class: IntArray  #: VehicleClass values


def draw_arrivals(
    corridor: Corridor,
    od: tuple[OdFlow, ...],
    cav_share: float,
    until_s: float,
    seed: int,
    poisson: bool = True,
) -> Arrivals:
    """Arrivals of each OD pair over [0, until_s) and each vehicle's class, from one seeded RNG.

    Pairs are drawn in table order (Poisson: exponential headways; else uniform ones), then all
    arrivals are merged by time (stable, so equal times keep table order).
    """
    if not np.isfinite(until_s):
        raise ValueError("until_s: must be finite")
    rng = np.random.default_rng(seed)
    origins, destinations = corridor.origins, corridor.destinations
    times: list[FloatArray] = []
    o_idx: list[IntArray] = []
    d_idx: list[IntArray] = []
    for flow in od:
        if flow.origin not in origins:
            raise ValueError(f"OD origin {flow.origin!r} is not one of {origins}")
        if flow.destination not in destinations:
            raise ValueError(f"OD destination {flow.destination!r} is not one of {destinations}")
        o, d = origins.index(flow.origin), destinations.index(flow.destination)
        if not corridor.reachable(o, d):
            raise ValueError(f"OD {flow.origin} -> {flow.destination}: exit is upstream")
        rate_vps = flow.flow_vph / 3600.0
        if rate_vps <= 0.0 or until_s <= 0.0:
            continue
        n_guess = int(rate_vps * until_s * 1.5 + 20)
        if poisson:
            t: FloatArray = np.cumsum(rng.exponential(1.0 / rate_vps, n_guess))
            while t[-1] < until_s:
                t = np.concatenate(
                    (t, t[-1] + np.cumsum(rng.exponential(1.0 / rate_vps, n_guess)))
                )
        else:
            t = np.asarray((np.arange(n_guess) + 1.0) / rate_vps, dtype=np.float64)
            while t[-1] < until_s:
                t = np.concatenate((t, t[-1] + (np.arange(n_guess) + 1.0) / rate_vps))
        t = np.asarray(t[t < until_s], dtype=np.float64)
        times.append(t)
        o_idx.append(np.full(t.size, o, np.int64))
        d_idx.append(np.full(t.size, d, np.int64))
    if not times:
        empty = np.zeros(0, np.int64)
        return Arrivals(np.zeros(0), empty, empty.copy(), empty.copy())
    t_all = np.concatenate(times)
    order = np.argsort(t_all, kind="stable")
    classes = (rng.random(t_all.size) < cav_share).astype(np.int64)
    return Arrivals(
        t_all[order], np.concatenate(o_idx)[order], np.concatenate(d_idx)[order], classes
    )
