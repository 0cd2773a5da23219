"""Cooperative merging at on-ramps (Hidas 2005): main-lane vehicles yield to merging ones."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from platoon.behaviour.lanechange.base import IntArray, LaneContext
from platoon.model.jit import kernel
from platoon.road.traffic import Columns, Neighbours
from platoon.types import controlled_mask


class NoMerging:
    """Nobody yields: an on-ramp vehicle merges only into a gap it finds."""

    yields = 0

    def yield_to_mergers(self, s: Columns, nb: Neighbours, ctx: LaneContext) -> Neighbours:
        """The view unchanged."""
        return nb


class CooperativeMerging:
    """Hidas 2005's courtesy yielding; keeps each yield (pair of ids) from step to step."""

    def __init__(self) -> None:
        self.yields = 0  #: vehicle-steps in which a lane-0 vehicle yielded to a merging one
        #: (yielder ids, ramp vehicle ids) of the yields of the last step
        self.pairs: tuple[IntArray, IntArray] = (np.zeros(0, np.int64),) * 2

    def yield_to_mergers(self, s: Columns, nb: Neighbours, ctx: LaneContext) -> Neighbours:
        """Cooperative merging (Hidas 2005): lane-0 vehicles yield to the on-ramp vehicles that
        could not merge yet, so that a saturated merge queues the main lanes, as real merge
        bottlenecks do, instead of the ramp.

        P. Hidas, "Modelling vehicle interactions in microscopic simulation of merging and
        weaving", Transportation Research Part C 13 (2005) 37-62: a vehicle that must change lanes
        and finds no acceptable gap asks the lag vehicle of the target lane to make one; the lag
        vehicle cooperates if the deceleration this takes is acceptable to it, and does so by
        following the changer as if it were its leader; the change happens once the gap is
        acceptable. Here the changer is every vehicle on an acceleration lane past
        `merge_after_m` (after this step's lane changes: it did not get in); its yielder is the
        nearest of the `yield_lookback` last lane-0 vehicles behind its front (the lag vehicle,
        else the next ones back: a vehicle too close to slow down lets the next one do it) that
        can take it as a virtual leader (each yielder the nearest ramp vehicle ahead), i.e.
        - the invariant holds behind it (`guard.gap_is_safe`: bumper gap >= min_gap, full braking
          stays within the guard), so the yield itself is safe;
        - following it over MOBIL's horizon takes no more than b_safe (KTH 2007 eq 1, the same
          limit as for the new follower of a lane change): Hidas's acceptable deceleration;
        - a platoon follower or joiner may yield too: its controller then keeps its spacing
          behind the merging vehicle, which opens the gap, and once that vehicle is in, the
          member has left its platoon (formation splits at a car that cut in) and leads the
          members behind it.
        The yielder's acceleration is then the smaller of its planner's acceleration behind the
        real leader and behind the virtual one (Hidas: the minimum of both car-following
        accelerations), given by substituting the virtual leader in its view of what is ahead
        where that binds harder: the real leader's constraint always applies, and a lower speed
        never breaks the guard's invariant behind the real leader. The merge itself is still
        the mandatory change of `Mobil.change_lanes`, with all its safety tests.
        """
        c, m, lc = ctx.corridor, ctx.model, ctx.params
        lane = s["lane"]
        prev_f, prev_r = self.pairs
        self.pairs = (np.zeros(0, np.int64), np.zeros(0, np.int64))
        if not c.on_ramps or lane.size == 0 or lane[0] >= 0 or lc.yield_lookback < 1:
            return nb
        lo, hi = int(lane.searchsorted(0)), int(lane.searchsorted(1))
        if hi == lo:
            return nb
        x, v, a, ids = s["position_m"], s["speed_mps"], s["accel_mps2"], s["vehicle_id"]
        group, sj, n = s["group"], m.road.jam_spacing_m, lane.size
        b, dt, v_f = ctx.brake_mps2, m.step_s, m.road.free_speed_mps
        # The ramp vehicle taken min_gap - (s_j - L) further back, so that a yielder stopped
        # behind it leaves the bumper gap the merge needs (`guard.gap_is_safe`'s min_gap).
        behind_m = max(s["length_m"][0] + lc.min_gap_m - sj, 0.0)
        params = np.array(
            [
                lc.merge_after_m,
                behind_m,
                sj,
                b,
                dt,
                lc.yield_lookback,
                0.25 * (b * dt) ** 2,
                2.0 * b,
            ]
        )
        w, adv = nb.virtual_speed_mps, nb.virtual_advance_m
        most = prev_f.size + lo * lc.yield_lookback
        pairs = np.empty((2, prev_f.size + lo), np.int64)  # (yielder, ramp vehicle) rows
        cand = np.empty((3, most), np.int64)  # ramp vehicle index, its row, yielder row
        spacing = np.empty(most)
        counts = np.zeros(3, np.int64)  # going-on yields, merging vehicles, candidates
        kernel(_candidates, ctx.planner.compiled)(
            x,
            v,
            lane,
            ids,
            c.ramp_start_m,
            prev_f,
            prev_r,
            lo,
            hi,
            np.zeros(0) if w is None else w,
            np.zeros(0) if adv is None else adv,
            params,
            pairs,
            cand,
            spacing,
            counts,
        )
        k = int(counts[2])
        r_c, f_c, sp_c = cand[1, :k], cand[2, :k], spacing[:k]
        # the controller drives a yielding member (`controlled_mask`), the RPA everyone else
        ctrl = controlled_mask(s["role"], s.get("link_head"))
        # Following it over MOBIL's horizon takes no more than b_safe (Hidas's acceptable
        # deceleration, KTH 2007 eq 1), for each candidate that passed the other tests.
        a_horizon = ctx.horizon_planner.accel(
            group[f_c],
            v[f_c],
            sp_c,
            v[r_c],
            a[r_c],
            ctrl[f_c],
            np.minimum(v_f, s["seek_cap_mps"][f_c]),
        ).accel_mps2
        n_pairs = kernel(_choose, ctx.planner.compiled)(
            x, cand[:, :k], a_horizon >= -lc.safe_decel_mps2, counts, pairs
        )
        if n_pairs == 0:
            return nb
        f, r = pairs[0, :n_pairs], pairs[1, :n_pairs]
        self.pairs = (ids[f], ids[r])
        self.yields += n_pairs
        # Where the virtual leader binds harder, it is what the yielder sees ahead.
        on = ctrl[f]
        cap = np.minimum(v_f, s["seek_cap_mps"][f])
        sp = x[r] - x[f] - behind_m
        real = ctx.planner.accel(
            group[f], v[f], nb.spacing_m[f], nb.ahead_speed_mps[f], nb.ahead_accel_mps2[f], on, cap
        ).accel_mps2
        virtual = ctx.planner.accel(group[f], v[f], sp, v[r], a[r], on, cap).accel_mps2
        yields_to = np.full(n, -1, np.int64)
        yields_to[f] = r
        bind = virtual < real
        r, f, sp = r[bind], f[bind], sp[bind]
        spacing_m, ahead_v, ahead_a = (
            nb.spacing_m.copy(),
            nb.ahead_speed_mps.copy(),
            nb.ahead_accel_mps2.copy(),
        )
        spacing_m[f], ahead_v[f], ahead_a[f] = sp, v[r], a[r]
        return replace(
            nb,
            spacing_m=spacing_m,
            ahead_speed_mps=ahead_v,
            ahead_accel_mps2=ahead_a,
            yields_to=yields_to,
        )


def _candidates(
    x: Any,
    v: Any,
    lane: Any,
    ids: Any,
    ramp_start: Any,
    prev_f: Any,
    prev_r: Any,
    lo: int,
    hi: int,
    w: Any,
    adv: Any,
    params: Any,
    pairs: Any,
    cand: Any,
    spacing: Any,
    counts: Any,
) -> None:
    """The yields that go on (last step's pairs, by id: the ramp vehicle still ahead on its
    ramp, the yielder in lane 0) into `pairs`; then for each merging vehicle without one, in
    table order, its candidate yielders (the lag vehicle of lane 0, rows lo..hi, then the next
    ones back) that are not yielding already, with the virtual spacing >= s_j in which full
    braking stays within the guard (`guard.can_brake_fully`): (its index, its row, the
    yielder's row) into `cand`, the virtual spacing into `spacing`. `counts`: yields going on,
    merging vehicles, candidates."""
    merge_after, behind_m, sj, b, dt = params[0], params[1], params[2], params[3], params[4]
    lookback = int(params[5])
    k4, two_b = params[6], params[7]  # 0.25 (B dt)^2 and 2 B, as `guard.safe_speed_mps` has them
    virtual = len(w) > 0
    n = len(x)
    served, busy = np.zeros(n, np.bool_), np.zeros(n, np.bool_)
    m = 0
    for p in range(len(prev_f)):
        f, r = -1, -1
        for q in range(n):
            if ids[q] == prev_f[p]:
                f = q
            if ids[q] == prev_r[p]:
                r = q
        if f < 0 or r < 0:
            continue
        if lane[f] == 0 and lane[r] < 0 and x[r] > x[f]:
            pairs[0, m], pairs[1, m] = f, r
            served[r], busy[f] = True, True
            m += 1
    counts[0] = m
    t, k = 0, 0
    for r in range(lo):  # the ramp lanes come first in the table
        if not x[r] - ramp_start[max(-lane[r] - 1, 0)] >= merge_after or served[r]:
            continue
        low, high = lo, hi  # np.searchsorted(x[lo:hi], x[r], "left") - 1: the lag vehicle
        while low < high:
            mid = (low + high) // 2
            if x[mid] < x[r]:
                low = mid + 1
            else:
                high = mid
        for back in range(lookback):
            f = low - 1 - back
            if f < lo:
                break
            sp = x[r] - x[f] - behind_m
            if busy[f] or not sp >= sj:
                continue
            wf = w[f] if virtual else v[f]
            room = (sp - adv[f] if virtual else sp - 0.0) - sj + v[r] * v[r] / two_b
            disc = k4 + two_b * room - b * wf * dt
            root = math.sqrt(disc if disc > 0.0 else 0.0)
            v_safe = -0.5 * b * dt + root if disc >= 0.0 else -1.0
            full_brake = wf - b * dt
            full_brake = full_brake if full_brake > 0.0 or full_brake != full_brake else 0.0
            if v_safe >= full_brake + 1e-6:
                cand[0, k], cand[1, k], cand[2, k], spacing[k] = t, r, f, sp
                k += 1
        t += 1
    counts[1], counts[2] = t, k


def _choose(x: Any, cand: Any, comfortable: Any, counts: Any, pairs: Any) -> int:
    """Each merging vehicle's yielder: its first (nearest) candidate that can follow it
    comfortably; appended to the going-on `pairs`, then per yielder the nearest ramp vehicle
    ahead only (np.lexsort by yielder, then the ramp vehicle's position). Returns how many."""
    m, k = counts[0], len(cand[0])
    last = -1
    for c in range(k):
        if comfortable[c] and cand[0, c] != last:  # the first that can, per merging vehicle
            pairs[0, m], pairs[1, m] = cand[2, c], cand[1, c]
            last = cand[0, c]
            m += 1
    for i in range(1, m):  # stable insertion sort by (yielder row, ramp vehicle position)
        f, r = pairs[0, i], pairs[1, i]
        j = i - 1
        while j >= 0 and (pairs[0, j] > f or (pairs[0, j] == f and x[pairs[1, j]] > x[r])):
            pairs[0, j + 1], pairs[1, j + 1] = pairs[0, j], pairs[1, j]
            j -= 1
        pairs[0, j + 1], pairs[1, j + 1] = f, r
    kept = 0
    for i in range(m):
        if i == 0 or pairs[0, i] != pairs[0, i - 1]:
            pairs[0, kept], pairs[1, kept] = pairs[0, i], pairs[1, i]
            kept += 1
    return kept
