"""Cooperative merging at on-ramps (Hidas 2005): main-lane vehicles yield to merging ones."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from platoon.behaviour.guard import can_brake_fully
from platoon.behaviour.lanechange.base import FloatArray, IntArray, LaneContext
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
        - it is not a platoon follower or joiner (those keep to their controller).
        The yielder's acceleration is then the smaller of its planner's acceleration behind the
        real leader and behind the virtual one (Hidas: the minimum of both car-following
        accelerations), given by substituting the virtual leader in its view of what is ahead
        where that binds harder: the real leader's constraint always applies, and a lower speed
        never breaks the guard's invariant behind the real leader. The merge itself is still
        the mandatory change of `Mobil.change_lanes`, with all its safety tests.
        """
        c, m, lc = ctx.corridor, ctx.model, ctx.params
        group = s["group"]
        ramp_start = c.ramp_start_m
        lane = s["lane"]
        prev_f, prev_r = self.pairs
        self.pairs = (np.zeros(0, np.int64), np.zeros(0, np.int64))
        if not c.on_ramps or lane.size == 0 or lane[0] >= 0 or lc.yield_lookback < 1:
            return nb
        x, v, a, role, ids = (
            s["position_m"],
            s["speed_mps"],
            s["accel_mps2"],
            s["role"],
            s["vehicle_id"],
        )
        lo, hi = (int(b) for b in np.searchsorted(lane, [0, 1]))
        if hi == lo:
            return nb
        sj, length = m.road.jam_spacing_m, s["length_m"]
        controlled = controlled_mask(role)
        ramp = lane < 0
        merging = ramp & (x - ramp_start[np.maximum(-lane - 1, 0)] >= lc.merge_after_m)

        def virtual_spacing(r: IntArray, f: IntArray) -> FloatArray:
            # The ramp vehicle taken min_gap - (s_j - L) further back, so that a yielder stopped
            # behind it leaves the bumper gap the merge needs (`guard.gap_is_safe`'s min_gap).
            return np.asarray(x[r] - x[f] - max(length[0] + lc.min_gap_m - sj, 0.0))

        # Yields that go on: the same pair as last step, while the ramp vehicle is still ahead
        # on its ramp and the yielder in lane 0 (from the state it was taken in, the planner
        # keeps the guard behind the virtual leader, as behind a real one).
        order = np.argsort(ids)

        def rows_of(vid: IntArray) -> IntArray:
            k = np.minimum(np.searchsorted(ids[order], vid), ids.size - 1)
            return np.where(ids[order][k] == vid, order[k], -1)

        f_old, r_old = rows_of(prev_f), rows_of(prev_r)
        ok = (f_old >= 0) & (r_old >= 0)
        f_old, r_old = f_old[ok], r_old[ok]
        ok = (lane[f_old] == 0) & ramp[r_old] & (x[r_old] > x[f_old]) & ~controlled[f_old]
        f_old, r_old = f_old[ok], r_old[ok]

        # New yields, for the merging vehicles without one.
        served = np.zeros(lane.size, bool)
        served[r_old] = True
        busy = np.zeros(lane.size, bool)
        busy[f_old] = True
        ramp_rows = np.flatnonzero(merging & ~served)
        j = np.searchsorted(x[lo:hi], x[ramp_rows], side="left") - 1  # the lag vehicle
        v_f = m.road.free_speed_mps
        chosen = np.full(ramp_rows.size, -1, np.int64)
        for back in range(lc.yield_lookback):
            open_ = (chosen < 0) & (j - back >= 0)
            if not open_.any():
                break
            r, f = ramp_rows[open_], lo + j[open_] - back
            sp = virtual_spacing(r, f)
            ok = ~controlled[f] & ~busy[f] & (sp >= sj)
            w = v[f] if nb.virtual_speed_mps is None else nb.virtual_speed_mps[f]
            adv = 0.0 if nb.virtual_advance_m is None else nb.virtual_advance_m[f]
            ok &= can_brake_fully(w, sp - adv, v[r], ctx.brake_mps2, sj, m.step_s)
            cap = np.minimum(v_f, s["seek_cap_mps"][f])
            a_horizon = ctx.horizon_planner.accel(
                group[f], v[f], sp, v[r], a[r], np.zeros(f.size, bool), cap
            ).accel_mps2
            ok &= a_horizon >= -lc.safe_decel_mps2
            chosen[np.flatnonzero(open_)[ok]] = f[ok]
        has = chosen >= 0
        r = np.concatenate((r_old, ramp_rows[has]))
        f = np.concatenate((f_old, chosen[has]))
        if r.size == 0:
            return nb
        order = np.lexsort((x[r], f))  # per yielder, the nearest ramp vehicle ahead first
        r, f = r[order], f[order]
        first = np.ones(f.size, bool)
        first[1:] = f[1:] != f[:-1]
        r, f = r[first], f[first]
        self.pairs = (ids[f], ids[r])
        self.yields += int(f.size)
        # Where the virtual leader binds harder, it is what the yielder sees ahead.
        no = np.zeros(f.size, bool)
        cap = np.minimum(v_f, s["seek_cap_mps"][f])
        sp = virtual_spacing(r, f)
        real = ctx.planner.accel(
            group[f], v[f], nb.spacing_m[f], nb.ahead_speed_mps[f], nb.ahead_accel_mps2[f], no, cap
        ).accel_mps2
        virtual = ctx.planner.accel(group[f], v[f], sp, v[r], a[r], no, cap).accel_mps2
        yields_to = np.full(lane.size, -1, np.int64)
        yields_to[f] = r
        bind = virtual < real
        r, f, sp = r[bind], f[bind], sp[bind]
        spacing, ahead_v, ahead_a = (
            nb.spacing_m.copy(),
            nb.ahead_speed_mps.copy(),
            nb.ahead_accel_mps2.copy(),
        )
        spacing[f], ahead_v[f], ahead_a[f] = sp, v[r], a[r]
        return replace(
            nb,
            spacing_m=spacing,
            ahead_speed_mps=ahead_v,
            ahead_accel_mps2=ahead_a,
            yields_to=yields_to,
        )
