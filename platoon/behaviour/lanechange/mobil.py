"""MOBIL lane changing (Kesting, Treiber & Helbing 2007) with mandatory merges and exits, the
CAVs' lane choice (free with a bias, or dedicated platooning lanes), and the project's
no-collision test (see `base` for the rules and sources).

The rules for each vehicle are three kernels (`_requests`, `_candidates`, `_decide`; compiled
in the engine, `platoon.model.jit`) around three calls of the motion planner. Each line of a
kernel is the numpy expression it stands for (`guard.gap_is_safe`, `base.mobil_incentive_mps2`,
`base.wants_change`, the composite-key search of the (lane, position) order), with its
operations in the same order, so the decisions are the same bits (`tests/test_multilane.py`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from platoon.behaviour.guard import FAR_SPACING_M
from platoon.behaviour.lanechange.base import LaneContext, resolve_conflicts
from platoon.model.jit import kernel
from platoon.road.traffic import Columns, Neighbours
from platoon.types import Role, VehicleClass

_NONE, _LEADER, _FOLLOWER, _JOINING = (int(r) for r in Role)  # (enum lookups cost per step)
_CAV = int(VehicleClass.CAV)


class Mobil:
    """KTH 2007's symmetric MOBIL with keep-right bias; changes take effect at once."""

    def change_lanes(
        self, s: Columns, nb: Neighbours, ctx: LaneContext, now_s: float, step: int
    ) -> int:
        """MOBIL with mandatory merges, exits and CAV lane policy; apply the chosen changes."""
        m, lc, c = ctx.model, ctx.params, ctx.corridor
        x, v, a, lane = s["position_m"], s["speed_mps"], s["accel_mps2"], s["lane"]
        n = x.size
        if n == 0 or (c.lanes == 1 and not c.on_ramps):
            return 0
        group, role, pid, ids = s["group"], s["role"], s["platoon_id"], s["vehicle_id"]
        v_f, b, dt = m.road.free_speed_mps, ctx.brake_mps2, m.step_s
        on = ctx.planner.compiled
        lanes_p = ctx.platoon_lanes
        rules = np.array(
            [
                now_s,
                lc.min_interval_s,
                lc.exit_lookahead_m_per_lane,
                lc.merge_after_m,
                len(c.off_ramps),  # the END destination
                min(lanes_p) if lanes_p else 0,  # the lowest platooning lane
                bool(lanes_p) and lc.dedicated,  # CAVs held to the platooning lanes
                c.lanes,
                max(round(lc.check_interval_s / m.step_s), 1),  # discretionary: every this
                0.0,
                len(c.on_ramps),
                c.length_m + 1.0e4,  # > any position: the composite sort key
                _LEADER,
                _FOLLOWER,
                _JOINING,
                _CAV,
            ],
            dtype=np.float64,
        )
        s["seek_cap_mps"] = np.full(n, np.inf)  # set again below for who still seeks a gap
        # Who may or must move, and where: left requests first, then right, in table order.
        i, target = np.empty(2 * n, np.int64), np.empty(2 * n, np.int64)
        to_left, mandatory = np.empty(2 * n, bool), np.empty(2 * n, bool)
        k = kernel(_requests, on)(
            x,
            lane,
            s["destination"],
            s["last_change_s"],
            s["vehicle_class"],
            role,
            np.bincount(pid)[pid],
            ids,
            c.destination_position_m,
            c.ramp_start_m,
            rules,
            step,
            i,
            to_left,
            mandatory,
            target,
        )
        if k == 0:
            return 0
        i, to_left, mandatory, target = i[:k], to_left[:k], mandatory[:k], target[:k]

        # New leader and follower in the target lane, the old follower and the leader it would
        # get (or the ramp end, or nothing), what each would see then, and the gap tests.
        j, nl, nf, of = (np.empty(k, np.int64) for _ in range(4))
        hyp_in = np.empty((4, 3 * k))  # speed, spacing, ahead speed, ahead accel
        need, safe = np.zeros(n, bool), np.empty(k, bool)
        w, adv = nb.virtual_speed_mps, nb.virtual_advance_m
        guard = np.array(
            [
                b,
                m.road.jam_spacing_m,
                dt,
                lc.min_gap_m,
                0.25 * (b * dt) ** 2,
                2.0 * b,
                FAR_SPACING_M,
            ]
        )
        kernel(_candidates, on)(
            i,
            target,
            x,
            v,
            a,
            lane,
            s["length_m"],
            nb.leader,
            c.ramp_end_m,
            np.zeros(0) if w is None else w,
            np.zeros(0) if adv is None else adv,
            rules,
            guard,
            j,
            nl,
            nf,
            of,
            hyp_in,
            need,
            safe,
        )

        # Accelerations (MOBIL's horizon) now, of the changers and their old and new followers,
        # and after the change; KTH 2007 eq 1 with the motion model's own step: the new
        # follower's next acceleration (rows without a new follower are planned, not read).
        rows, groups, ctrl = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, bool)
        now_in = np.empty((5, n))
        caps = np.array([_JOINING, _FOLLOWER, ctx.catchup_speed_mps, v_f])
        m_now = kernel(_now_inputs, on)(
            need,
            group,
            v,
            nb.spacing_m,
            nb.ahead_speed_mps,
            nb.ahead_accel_mps2,
            role,
            caps,
            rows,
            groups,
            ctrl,
            now_in,
        )
        a_now = np.zeros(n)
        now_in = now_in[:, :m_now]
        a_now[rows[:m_now]] = ctx.horizon_planner.accel(
            groups[:m_now], now_in[0], now_in[1], now_in[2], now_in[3], ctrl[:m_now], now_in[4]
        ).accel_mps2
        nf0, of0 = np.maximum(nf, 0), np.maximum(of, 0)
        cap, no = np.full(3 * k, v_f), np.zeros(3 * k, bool)
        groups = np.concatenate((group[i], group[nf0], group[of0]))
        hyp = ctx.horizon_planner.accel(
            groups, hyp_in[0], hyp_in[1], hyp_in[2], hyp_in[3], no, cap
        ).accel_mps2
        new_f = slice(k, 2 * k)
        a_n_step = ctx.planner.accel(
            groups[new_f], hyp_in[0, new_f], hyp_in[1, new_f], v[i], a[i], no[:k], cap[:k]
        ).accel_mps2
        incentive, go = np.empty(k), np.empty(k, bool)
        weights = np.array(
            [
                lc.politeness,
                lc.threshold_mps2,
                lc.bias_right_mps2,
                -lc.safe_decel_mps2,
                lc.seek_speed_delta_mps,
            ]
        )
        # A CAV's bias into the platooning lanes (+1 into them, -1 out of them, else 0).
        toward = np.zeros(k)
        if lanes_p and lc.platooning_lane_bias_mps2 != 0.0:
            here, there = np.isin(lane[i], lanes_p), np.isin(target, lanes_p)
            toward = np.where(s["vehicle_class"][i] == _CAV, there.astype(float) - here, 0.0)
            toward *= lc.platooning_lane_bias_mps2
        kernel(_decide, on)(
            i,
            nl,
            nf,
            of,
            to_left,
            mandatory,
            a_now,
            hyp,
            a_n_step,
            v,
            weights,
            toward,
            safe,
            incentive,
            go,
            s["seek_cap_mps"],
        )
        if not go.any():
            return 0
        sel = np.flatnonzero(go)
        # One change per vehicle, then one vehicle per gap (the gap: target lane and position j).
        sel = sel[resolve_conflicts(i[sel], mandatory[sel], incentive[sel], ids[i[sel]])]
        gap_id = (target[sel] + len(c.on_ramps)) * (n + 1) + j[sel]
        sel = sel[resolve_conflicts(gap_id, mandatory[sel], incentive[sel], ids[i[sel]])]
        movers = i[sel]
        lane[movers] = target[sel]
        s["last_change_s"][movers] = now_s
        # A CAV that changes lanes leaves its platoon; its followers split off at formation.
        role[movers], pid[movers] = _NONE, 0
        return int(movers.size)


def _requests(
    x: Any,
    lane: Any,
    dest: Any,
    last_change: Any,
    cls: Any,
    role: Any,
    platoon_size: Any,
    vid: Any,
    dest_x: Any,
    ramp_start: Any,
    rules: Any,
    turn_of: int,
    rows: Any,
    to_left: Any,
    mandatory: Any,
    target: Any,
) -> int:
    """Each vehicle's lane-change requests: mandatory (merge from an acceleration lane, move
    right for an exit, a CAV towards dedicated platooning lanes) or discretionary (its turn, every
    `rules[8]` steps from `turn_of`, and free to move). Written to `rows`, `to_left`,
    `mandatory`, `target` (2 x vehicles long): the left requests, then the right ones, each in
    table order. Returns how many."""
    now, min_interval, look, merge_after = rules[0], rules[1], rules[2], rules[3]
    end_dest, low, policy, lanes = rules[4], rules[5], rules[6] != 0.0, rules[7]
    every, on_ramps = int(rules[8]), rules[10] > 0.0
    leader, follower, joining, cav = rules[12], rules[13], rules[14], rules[15]
    n = len(x)
    left, right = 0, n  # the right requests first go to the second half
    for q in range(n):
        ln = lane[q]
        ramp = ln < 0
        exiting = dest[q] != end_dest
        turn = (vid[q] + turn_of) % every == 0
        if not (turn or ramp or exiting or (policy and cls[q] == cav)):
            continue  # no mandatory change, and not its turn for a discretionary one
        ready = now - last_change[q] >= min_interval
        to_go = dest_x[dest[q]] - x[q]
        need_right = exiting and ln > 0 and to_go <= (ln + 1) * look
        exit_zone = exiting and to_go <= (ln + 2) * look  # may drift right, not be held left
        merge = False
        if on_ramps and ramp:
            merge = x[q] - ramp_start[max(-ln - 1, 0)] >= merge_after
        restricted = cls[q] == cav and policy and not exit_zone
        cav_in = restricted and ln >= 0 and ln < low
        r = role[q]
        in_platoon = r in (follower, joining) or (r == leader and platoon_size[q] >= 2)
        free = ready and turn and not ramp and not in_platoon and not need_right and not cav_in
        must = ready and (merge or cav_in)
        if must or (free and ln + 1 < lanes and not exit_zone):  # left (it would come back)
            rows[left], to_left[left], mandatory[left] = q, True, must
            target[left] = 0 if ramp else ln + 1
            left += 1
        must = ready and need_right
        if must or (free and ln >= 1 and not (restricted and ln - 1 < low)):  # right
            rows[right], to_left[right], mandatory[right] = q, False, must
            target[right] = ln - 1
            right += 1
    for t in range(right - n):  # the right requests after the left ones
        rows[left + t], to_left[left + t] = rows[n + t], to_left[n + t]
        mandatory[left + t], target[left + t] = mandatory[n + t], target[n + t]
    return left + right - n


def _candidates(
    i: Any,
    target: Any,
    x: Any,
    v: Any,
    a: Any,
    lane: Any,
    length: Any,
    leader: Any,
    ramp_end: Any,
    w: Any,
    adv: Any,
    rules: Any,
    guard: Any,
    j_out: Any,
    nl_out: Any,
    nf_out: Any,
    of_out: Any,
    hyp_in: Any,
    need: Any,
    safe: Any,
) -> None:
    """For each request: the gap in the target lane (`j`: its place in the (lane, position)
    order, by the composite key), the new leader and follower, the old follower (-1: none);
    the speed, spacing, ahead speed and ahead accel of the changer, the new and the old
    follower after the change (`hyp_in`, 3 x requests); who needs an acceleration now; and
    `guard.gap_is_safe` for the changer behind its new leader and the new follower behind it."""

    def gap_is_safe(spacing: float, lead_v: float, lead_len: float, w: float, adv: float) -> bool:
        # guard.gap_is_safe of a pair with a leader: the bumper gap, and full braking within
        # guard.safe_speed_mps (can_brake_fully) for the follower (its virtual vehicle)
        b, sj, dt, min_gap, k4, two_b = guard[0], guard[1], guard[2], guard[3], guard[4], guard[5]
        gap_ok = spacing - lead_len >= min_gap
        room = spacing - adv - sj + lead_v * lead_v / two_b
        disc = k4 + two_b * room - b * w * dt
        v_safe = -0.5 * b * dt + math.sqrt(disc if disc > 0.0 else 0.0) if disc >= 0.0 else -1.0
        full_brake = w - b * dt
        full_brake = full_brake if full_brake > 0.0 or full_brake != full_brake else 0.0
        return gap_ok and v_safe >= full_brake + 1e-6

    n, k = len(x), len(i)
    n_ramps, span, far = rules[10], rules[11], guard[6]
    virtual = len(w) > 0
    for r in range(k):
        c, t = i[r], target[r]
        value = (t + n_ramps) * span + x[c]
        lo_, hi_ = 0, n  # np.searchsorted(key, value, "left")
        while lo_ < hi_:
            mid = (lo_ + hi_) // 2
            if (lane[mid] + n_ramps) * span + x[mid] < value:  # the composite key
                lo_ = mid + 1
            else:
                hi_ = mid
        j = lo_
        jc, jf = min(j, n - 1), max(j - 1, 0)
        nl = jc if j < n and lane[jc] == t else -1
        nf = jf if j >= 1 and lane[jf] == t else -1
        of = c - 1 if c >= 1 and lane[max(c - 1, 0)] == lane[c] else -1
        ol = leader[c] if of >= 0 else -1
        wall = lane[c] < 0 and leader[c] < 0  # the old follower would face the ramp's end
        j_out[r], nl_out[r], nf_out[r], of_out[r] = j, nl, nf, of
        need[c] = True
        if nf >= 0:
            need[nf] = True
        if of >= 0:
            need[of] = True
        ld, f, o, lo = max(nl, 0), max(nf, 0), max(of, 0), max(ol, 0)
        # the changer behind its new leader
        hyp_in[0, r] = v[c]
        hyp_in[1, r] = x[ld] - x[c] if nl >= 0 else far
        hyp_in[2, r] = v[ld] if nl >= 0 else v[c]
        hyp_in[3, r] = a[ld] if nl >= 0 else 0.0
        # the new follower behind the changer
        hyp_in[0, k + r] = v[f]
        hyp_in[1, k + r] = x[c] - x[f] if nf >= 0 else far
        hyp_in[2, k + r] = v[c]
        hyp_in[3, k + r] = a[c]
        # the old follower behind the changer's old leader (or the ramp's end, or nothing)
        hyp_in[0, 2 * k + r] = v[o]
        if ol >= 0:
            sp_o, av_o, aa_o = x[lo] - x[o], v[lo], a[lo]
        elif wall:
            sp_o, av_o, aa_o = ramp_end[max(-lane[o] - 1, 0)] - x[o], 0.0, 0.0
        else:
            sp_o, av_o, aa_o = far, v[o], 0.0
        hyp_in[1, 2 * k + r], hyp_in[2, 2 * k + r], hyp_in[3, 2 * k + r] = sp_o, av_o, aa_o
        ok = True
        for pair in range(2):  # (new leader, changer), then (changer, new follower)
            lead, back = (nl, c) if pair == 0 else (c if nf >= 0 else -1, f)
            if lead >= 0:
                ok = ok and gap_is_safe(
                    x[lead] - x[back],
                    v[lead],
                    length[lead],
                    w[back] if virtual else v[back],
                    adv[back] if virtual else 0.0,
                )
        safe[r] = ok


def _now_inputs(
    need: Any,
    group: Any,
    v: Any,
    spacing: Any,
    ahead_v: Any,
    ahead_a: Any,
    role: Any,
    caps: Any,
    rows: Any,
    groups: Any,
    controlled: Any,
    inputs: Any,
) -> int:
    """The vehicles whose acceleration now MOBIL needs (`need`: the changers and their old and
    new followers), in table order: their rows, types, whether the controller drives them
    (followers, joiners) and their speed, spacing, ahead speed, ahead accel and speed cap (the
    catch-up speed for joiners, else v_f) in `inputs`; returns how many."""
    joining, follower, catchup, v_f = caps[0], caps[1], caps[2], caps[3]
    m = 0
    for q in range(len(need)):
        if need[q]:
            rows[m], groups[m] = q, group[q]
            controlled[m] = role[q] == follower or role[q] == joining
            inputs[0, m], inputs[1, m], inputs[2, m] = v[q], spacing[q], ahead_v[q]
            inputs[3, m] = ahead_a[q]
            inputs[4, m] = catchup if role[q] == joining else v_f
            m += 1
    return m


def _decide(
    i: Any,
    nl: Any,
    nf: Any,
    of: Any,
    to_left: Any,
    mandatory: Any,
    a_now: Any,
    hyp: Any,
    a_n_step: Any,
    v: Any,
    weights: Any,
    toward: Any,
    safe: Any,
    incentive: Any,
    go: Any,
    seek_cap: Any,
) -> None:
    """Each request's incentive (`base.mobil_incentive_mps2`: a_n = a_n' without a new
    follower, a_o = a_o' without an old one; plus `toward`, a CAV's platooning-lane bias),
    KTH 2007 eq 1 for the new follower, whether it
    goes (`base.wants_change` for the discretionary ones), and for an exit without a safe gap
    the speed cap that lets it drift back along the target lane (the vehicle behind there,
    else the one ahead, sets the pace)."""
    politeness, threshold, bias, min_decel, delta = (
        weights[0],
        weights[1],
        weights[2],
        weights[3],
        weights[4],
    )
    k = len(i)
    for r in range(k):
        c = i[r]
        a_c_new, a_n_new, a_o_new = hyp[r], hyp[k + r], hyp[2 * k + r]
        a_n = a_now[nf[r]] if nf[r] >= 0 else a_n_new
        a_o = a_now[of[r]] if of[r] >= 0 else a_o_new
        inc = (a_c_new - a_now[c]) + politeness * ((a_n_new - a_n) + (a_o_new - a_o))
        if toward[r] != 0.0:
            inc += toward[r]
        ok = safe[r] and (nf[r] < 0 or a_n_step[r] >= min_decel)
        wants = inc > threshold + (bias if to_left[r] else -bias)
        g = ok and (mandatory[r] or wants)
        incentive[r], go[r] = inc, g
        if mandatory[r] and not to_left[r] and not g:
            pace = v[nf[r]] if nf[r] >= 0 else (v[nl[r]] if nl[r] >= 0 else math.inf)
            d = pace - delta
            seek_cap[c] = d if d > 0.0 or d != d else 0.0
