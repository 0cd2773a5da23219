"""MOBIL lane changing (Kesting, Treiber & Helbing 2007) with mandatory merges and exits, the
CAV lane policy, and the project's no-collision test (see `base` for the rules and sources)."""

from __future__ import annotations

import numpy as np

from platoon.behaviour.guard import FAR_SPACING_M, gap_is_safe
from platoon.behaviour.lanechange.base import (
    BoolArray,
    FloatArray,
    IntArray,
    LaneContext,
    mobil_incentive_mps2,
    resolve_conflicts,
    wants_change,
)
from platoon.road.traffic import Columns, Neighbours
from platoon.types import Role, VehicleClass, controlled_mask


class Mobil:
    """KTH 2007's symmetric MOBIL with keep-right bias; changes take effect at once."""

    def change_lanes(
        self, s: Columns, nb: Neighbours, ctx: LaneContext, now_s: float, step: int
    ) -> int:
        """MOBIL with mandatory merges, exits and CAV lane policy; apply the chosen changes."""
        m, lc, c = ctx.model, ctx.params, ctx.corridor
        now = now_s
        group = s["group"]
        ramp_start, ramp_end = c.ramp_start_m, c.ramp_end_m
        dest_x, end_dest = c.destination_position_m, len(c.off_ramps)
        span_m = c.length_m + 1.0e4  # > any position: the composite sort key
        platoon_lanes = ctx.platoon_lanes
        x, v, a, lane = s["position_m"], s["speed_mps"], s["accel_mps2"], s["lane"]
        n = x.size
        if n == 0 or (c.lanes == 1 and not c.on_ramps):
            return 0
        role, pid, cls = s["role"], s["platoon_id"], s["vehicle_class"]
        v_f = m.road.free_speed_mps
        controlled = controlled_mask(role)

        # Who may or must move, and where.
        dest = s["destination"]
        exiting = dest != end_dest
        to_go = dest_x[dest] - x
        look = lc.exit_lookahead_m_per_lane
        ramp = lane < 0
        ready = now - s["last_change_s"] >= lc.min_interval_s
        need_right = exiting & (lane > 0) & (to_go <= (lane + 1) * look)
        exit_zone = exiting & (to_go <= (lane + 2) * look)  # may drift right, not be held left
        no_left = exit_zone  # a move left would have to come back
        ramp_idx = np.maximum(-lane - 1, 0)
        merge = (
            ramp & (x - ramp_start[ramp_idx] >= lc.merge_after_m)
            if c.on_ramps
            else (np.zeros(n, bool))
        )
        low = min(platoon_lanes) if platoon_lanes else 0
        restricted = (cls == VehicleClass.CAV) & bool(platoon_lanes) & ~exit_zone
        cav_in = restricted & (lane >= 0) & (lane < low)
        size = np.bincount(pid)
        in_platoon = controlled | ((role == Role.LEADER) & (size[pid] >= 2))
        every = max(round(lc.check_interval_s / m.step_s), 1)
        turn = (s["vehicle_id"] + step) % every == 0
        free = ready & turn & ~ramp & ~in_platoon & ~need_right & ~cav_in
        left_ok = (lane + 1 < c.lanes) & ~no_left
        right_ok = (lane >= 1) & ~(restricted & (lane - 1 < low))
        mand_left = ready & (merge | cav_in)
        mand_right = ready & need_right
        req_left = mand_left | (free & left_ok)
        req_right = mand_right | (free & right_ok)
        s["seek_cap_mps"] = np.full(n, np.inf)  # set again below for who still seeks a gap
        rows_l, rows_r = np.flatnonzero(req_left), np.flatnonzero(req_right)
        i = np.concatenate((rows_l, rows_r))
        if i.size == 0:
            return 0
        to_left = np.concatenate((np.ones(rows_l.size, bool), np.zeros(rows_r.size, bool)))
        mandatory = np.concatenate((mand_left[rows_l], mand_right[rows_r]))
        target = np.where(to_left, np.where(ramp[i], 0, lane[i] + 1), lane[i] - 1)

        # New leader and follower in the target lane: search the (lane, position) order.
        n_ramps = len(c.on_ramps)
        key = (lane + n_ramps) * span_m + x
        j = np.searchsorted(key, (target + n_ramps) * span_m + x[i], side="left")
        jc = np.minimum(j, n - 1)
        nl = np.where((j < n) & (lane[jc] == target), jc, -1)
        jf = np.maximum(j - 1, 0)
        nf = np.where((j >= 1) & (lane[jf] == target), jf, -1)
        # Old follower and the old leader it would get (or the ramp end / nothing).
        of = np.where((i >= 1) & (lane[np.maximum(i - 1, 0)] == lane[i]), i - 1, -1)

        def ahead_of(who: IntArray, lead: IntArray, wall: BoolArray) -> tuple[FloatArray, ...]:
            """Spacing, ahead speed and accel of `who` behind `lead` (-1: the wall or none)."""
            w, ld = np.maximum(who, 0), np.maximum(lead, 0)
            has = lead >= 0
            sp = np.where(has, x[ld] - x[w], FAR_SPACING_M)
            if wall.any():
                sp = np.where(~has & wall, ramp_end[ramp_idx[w]] - x[w], sp)
            av = np.where(has, v[ld], np.where(wall, 0.0, v[w]))
            aa = np.where(has, a[ld], 0.0)
            return sp, av, aa

        # Accelerations now (MOBIL's horizon) of the changers and their old and new followers.
        need = np.unique(np.concatenate((i, nf[nf >= 0], of[of >= 0])))
        a_now = np.zeros(n)
        a_now[need] = ctx.horizon_planner.accel(
            group[need],
            v[need],
            nb.spacing_m[need],
            nb.ahead_speed_mps[need],
            nb.ahead_accel_mps2[need],
            controlled[need],
            np.where(role[need] == Role.JOINING, ctx.catchup_speed_mps, v_f),
        ).accel_mps2
        no_wall = np.zeros(i.size, bool)
        ol = np.where(of >= 0, nb.leader[i], -1)
        sp_c, av_c, aa_c = ahead_of(i, nl, no_wall)
        sp_n = np.where(nf >= 0, x[i] - x[np.maximum(nf, 0)], FAR_SPACING_M)
        sp_o, av_o, aa_o = ahead_of(of, ol, ramp[i] & (nb.leader[i] < 0))
        fv, ov = v[np.maximum(nf, 0)], v[np.maximum(of, 0)]
        k = i.size
        hyp = ctx.horizon_planner.accel(
            np.concatenate((group[i], group[np.maximum(nf, 0)], group[np.maximum(of, 0)])),
            np.concatenate((v[i], fv, ov)),
            np.concatenate((sp_c, sp_n, sp_o)),
            np.concatenate((av_c, v[i], av_o)),
            np.concatenate((aa_c, a[i], aa_o)),
            np.zeros(3 * k, bool),
            np.full(3 * k, v_f),
        ).accel_mps2
        a_c_new, a_n_new, a_o_new = hyp[:k], hyp[k : 2 * k], hyp[2 * k :]
        a_n = np.where(nf >= 0, a_now[np.maximum(nf, 0)], a_n_new)
        a_n_new = np.where(nf >= 0, a_n_new, a_n)
        a_o = np.where(of >= 0, a_now[np.maximum(of, 0)], a_o_new)
        a_o_new = np.where(of >= 0, a_o_new, a_o)
        incentive = mobil_incentive_mps2(
            a_now[i], a_c_new, a_n, a_n_new, a_o, a_o_new, lc.politeness
        )
        length = s["length_m"]
        b, sj, dt = ctx.brake_mps2, m.road.jam_spacing_m, m.step_s
        # followers brake as their virtual vehicles do (drivetrain lag or delay), if any
        w, adv = nb.virtual_speed_mps, nb.virtual_advance_m
        safe = gap_is_safe(
            np.where(nl >= 0, x[np.maximum(nl, 0)], np.inf),
            v[np.maximum(nl, 0)],
            length[np.maximum(nl, 0)],
            x[i],
            v[i],
            b,
            sj,
            dt,
            lc.min_gap_m,
            None if w is None else w[i],
            0.0 if adv is None else adv[i],
        )
        safe &= gap_is_safe(
            np.where(nf >= 0, x[i], np.inf),
            v[i],
            length[i],
            x[np.maximum(nf, 0)],
            fv,
            b,
            sj,
            dt,
            lc.min_gap_m,
            None if w is None else w[np.maximum(nf, 0)],
            0.0 if adv is None else adv[np.maximum(nf, 0)],
        )
        # KTH 2007 eq 1 with the motion model's own step: the new follower's next acceleration.
        has_nf = np.flatnonzero(nf >= 0)
        a_n_step = ctx.planner.accel(
            group[np.maximum(nf, 0)][has_nf],
            fv[has_nf],
            sp_n[has_nf],
            v[i[has_nf]],
            a[i[has_nf]],
            np.zeros(has_nf.size, bool),
            np.full(has_nf.size, v_f),
        ).accel_mps2
        safe[has_nf] &= a_n_step >= -lc.safe_decel_mps2
        go = safe & (mandatory | wants_change(incentive, to_left, lc))
        # Exits without a safe gap: drift back along the target lane (the vehicle behind there,
        # else the one ahead, sets the pace), until the next step finds a gap.
        seek = mandatory & ~to_left & ~go
        pace = np.where(nf >= 0, fv, np.where(nl >= 0, v[np.maximum(nl, 0)], np.inf))
        s["seek_cap_mps"][i[seek]] = np.maximum(pace[seek] - lc.seek_speed_delta_mps, 0.0)
        if not go.any():
            return 0
        sel = np.flatnonzero(go)
        ids = s["vehicle_id"][i[sel]]
        # One change per vehicle, then one vehicle per gap (the gap: target lane and position j).
        one = resolve_conflicts(i[sel], mandatory[sel], incentive[sel], ids)
        sel = sel[one]
        gap_id = (target[sel] + n_ramps) * (n + 1) + j[sel]
        sel = sel[
            resolve_conflicts(gap_id, mandatory[sel], incentive[sel], s["vehicle_id"][i[sel]])
        ]
        movers = i[sel]
        lane[movers] = target[sel]
        s["last_change_s"][movers] = now
        # A CAV that changes lanes leaves its platoon; its followers split off at formation.
        role[movers], pid[movers] = Role.NONE, 0
        return int(movers.size)
