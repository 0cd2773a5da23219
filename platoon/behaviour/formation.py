"""Dynamic platoon formation (paper p. 9): join by catch-up, lead on time-out, split on loss.

A pure function over the vehicles of one lane ordered front to back, so the embedded engine and the
coordinator node apply the same rules. Rules, all parameters in `Platooning`:
- a CAV not in a platoon of two or more (new, or leading alone) joins the platoon of the CAV just
  ahead if that one is within `join_range_m` and its platoon has room (`max_size`, joiners
  count); with `join_reach_check` (an option, not the paper's) only if the catch-up can succeed
  within `catchup_max_s` (`join_reach_m`: far or slow CAVs would otherwise start joins doomed
  to time out, each a burst of throttle);
- a joiner may drive at `catchup_speed_factor` v_f; within `join_tolerance_m` of its desired
  spacing it is a follower; after `catchup_max_s` it leads a new platoon of its own (the
  paper's rule) and waits `join_retry_s` before it tries to join once more;
- a member whose vehicle ahead is no longer of its platoon (the leader left the road, a car cut in)
  or whose V2V link to it has degraded (`linked`, `platoon.behaviour.degradation`) splits off:
  it and the members behind it keep the old id if the old platoon has lost its leader, else they
  take a new id, with the split-off member as leader; a degraded CAV joins no one until its
  link has recovered;
- per-link platoons (`cut`: the vehicle ahead is on the next link and does not count): a member
  cut off at a link end heads the new platoon and keeps the cooperative controller behind the
  vehicle ahead (`link_head`), rather than falling back to the road's car-following model,
  which at a platoon's spacing wants a much lower speed and coasts; it stays a head while it
  leads and the vehicle ahead is a CAV of a platoon, over its link's cut or behind it, and its
  link is cooperative, and (leading alone) it may join the platoon ahead once on its link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoon.model.dynamics import kernel_constants
from platoon.model.jit import kernel
from platoon.model.params import KMH_PER_MPS, Model
from platoon.types import Role

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass
class FormationState:
    """Per-vehicle formation state, arrays in lane order (front first); updated in place."""

    role: IntArray
    platoon_id: IntArray  #: 0 = none
    join_since_s: FloatArray  #: when the current join began (JOINING only)
    retry_at_s: FloatArray  #: no join attempt before this time
    next_platoon_id: int = 1
    #: scratch of platoon sizes by id, all zeros between calls (kept by a caller that applies
    #: the rules at every step, so it is not allocated, as large as the ids, every time)
    sizes: IntArray | None = None
    #: leaders that head a platoon cut at a link end, driven by the controller (None: none yet)
    link_head: BoolArray | None = None

    def new_platoon(self) -> int:
        """A fresh platoon id."""
        pid = self.next_platoon_id
        self.next_platoon_id += 1
        return pid


def join_reach_m(
    speed_mps: FloatArray,
    ahead_speed_mps: FloatArray,
    model: Model,
    time_gap_s: FloatArray | None = None,
    compiled: bool = False,
) -> FloatArray:
    """The largest spacing error (eq 11, at the joiner's speed) that a join can close to within
    `join_tolerance_m` in `catchup_max_s` T [derived, ideal vehicle under eq 13 and its caps].

    A join is the paper's catch-up: the joiner speeds up at a(gamma) to the catch-up speed v_c
    (t1 = (v_c - v) / a, gaining d1 = (v_c^2 - v^2) / (2 a) - v_a t1 on the vehicle ahead at
    v_a), closes at dv = v_c - v_a until eq 13 stops asking for speed (e1 = dv / lambda), then
    the error decays as e1 exp(-lambda t) (t3 = ln(e1 / tol) / lambda): it closes
    h dv + d1 + e1 + dv (T - t1 - t3), plus h (v_a - v) at its own speed. A joiner that need
    not reach v_c (v + a (T - t_b) / 2 <= v_c) may instead speed up and ease off under eq 13,
    closing about a (T - t_b)^2 / 4, where t_b = ln(e_b / tol) / lambda is the decay from
    e_b = a h / lambda, the error below which eq 13 asks less than a(gamma). The larger of the
    two; -inf where v_c <= v_a. Two kernels around numpy's log (`compiled` as in
    `update_formation`).
    """
    rules, ctrl, road, veh = model.platooning, model.controller, model.road, model.vehicle
    v = np.asarray(speed_mps, dtype=np.float64)
    va = np.asarray(ahead_speed_mps, dtype=np.float64)
    n = v.size
    h = np.full(n, ctrl.time_gap_s) if time_gap_s is None else np.asarray(time_gap_s, np.float64)
    k = np.array(  # each as the numpy functions compute it (Python floats, left to right)
        [
            rules.catchup_speed_factor * road.free_speed_mps,  # v_c
            ctrl.gain_per_s,
            rules.join_tolerance_m,
            rules.catchup_max_s,
            *kernel_constants(veh, road),
            KMH_PER_MPS,
        ]
    )
    work, logs, reach = np.empty((6, n)), np.empty((2, n)), np.empty(n)
    kernel(_reach_before_logs, compiled)(v, va, h, k, work, logs)
    logs = np.log(logs)  # numpy's log (its own, not the C library's: the same bits as before)
    kernel(_reach_after_logs, compiled)(v, va, h, k, work, logs, reach)
    return reach


def _reach_before_logs(v: Any, va: Any, h: Any, k: Any, work: Any, logs: Any) -> None:
    """`join_reach_m` up to its logarithms: u = min(v, v_c), a = max(a(gamma), 0.1) (dynamics
    .throttle_accel_mps2), dv, e1, t1, d1 into `work`; the logs' arguments into `logs`."""
    vc, lam, tol = k[0], k[1], k[2]
    for i in range(len(v)):
        u = v[i] if v[i] < vc or v[i] != v[i] else vc
        v_kmh = u * k[13]
        resist = (k[4] * u * u + k[5] * (k[6] * v_kmh + k[7]) / 1000.0) + k[8]
        engine = k[9] / v_kmh if v_kmh != 0.0 else k[9] * math.copysign(math.inf, v_kmh)
        force = engine if engine < k[10] or engine != engine else k[10]
        a = (k[11] * force - resist) / k[12]
        accel = a if a > 0.1 or a != a else 0.1
        dv = vc - va[i]
        e1 = dv / lam
        e1 = e1 if e1 > tol or e1 != e1 else tol
        t1 = (vc - u) / accel
        d1 = (vc * vc - u * u) / (2.0 * accel) - va[i] * t1
        work[0, i], work[1, i], work[2, i] = u, accel, dv
        work[3, i], work[4, i], work[5, i] = e1, t1, d1
        e_b = accel * h[i] / lam
        logs[0, i] = e1 / tol
        logs[1, i] = (e_b if e_b > tol or e_b != e_b else tol) / tol


def _reach_after_logs(v: Any, va: Any, h: Any, k: Any, work: Any, logs: Any, reach: Any) -> None:
    """`join_reach_m` from its logarithms on: the larger of the two catch-ups, -inf where the
    vehicle ahead is at least as fast as the catch-up speed."""
    vc, lam, t_max = k[0], k[1], k[3]
    for i in range(len(v)):
        u, accel, dv, e1, t1, d1 = (
            work[0, i],
            work[1, i],
            work[2, i],
            work[3, i],
            work[4, i],
            work[5, i],
        )
        t3 = logs[0, i] / lam
        speed_up = h[i] * dv + d1 + e1 + dv * (t_max - t1 - t3) + h[i] * (va[i] - v[i])
        # Or, if it need not reach v_c: speed up, then ease off under eq 13 (decay from e_b).
        ease = t_max - logs[1, i] / lam
        ease = ease if ease > 0.0 or ease != ease else 0.0
        short = accel * ease * ease / 4.0 if u + accel * ease / 2.0 <= vc else -math.inf
        best = speed_up if speed_up > short or speed_up != speed_up else short
        reach[i] = best if dv > 0.0 else -math.inf


def platoon_index(platoon_id: IntArray) -> IntArray:
    """Each vehicle's place in its platoon (0 = leader), counting runs of equal ids front first."""
    index = np.zeros(platoon_id.size, np.int64)
    for i in range(1, platoon_id.size):
        if platoon_id[i] > 0 and platoon_id[i] == platoon_id[i - 1]:
            index[i] = index[i - 1] + 1
    return index


def update_formation(
    state: FormationState,
    now_s: float,
    is_cav: BoolArray,
    ahead: IntArray,
    spacing_m: FloatArray,
    speed_mps: FloatArray,
    ahead_speed_mps: FloatArray,
    model: Model,
    time_gap_s: FloatArray | None = None,
    linked: BoolArray | None = None,
    compiled: bool = False,
    cut: BoolArray | None = None,
) -> None:
    """Apply the formation rules once; `ahead[i]` is the index of the vehicle ahead or -1
    (`spacing_m` and `ahead_speed_mps` then FAR_SPACING_M and the own speed); `time_gap_s` is
    each vehicle's h_des where the fleet is heterogeneous (else the model's); `linked` marks
    the CAVs in cooperative link mode (None: all); `cut` the vehicles whose vehicle ahead is on
    the next link (per-link platoons; None: none). The rules are two kernels (`_splits_joins`,
    then `join_reach_m`, then `_candidates`), run compiled if `compiled` (the engine), else
    interpreted (the coordinator node), with the same bits."""
    rules = model.platooning
    n = state.role.size
    h = (
        np.full(n, model.controller.time_gap_s)
        if time_gap_s is None
        else np.asarray(time_gap_s, dtype=np.float64)
    )
    params = np.array(
        [
            now_s,
            model.road.jam_spacing_m,
            rules.join_tolerance_m,
            rules.catchup_max_s,
            rules.join_range_m,
            rules.max_size,
            rules.join_retry_s,
        ],
        dtype=np.float64,
    )
    ahead = np.asarray(ahead, dtype=np.int64)
    spacing = np.asarray(spacing_m, dtype=np.float64)
    speed = np.asarray(speed_mps, dtype=np.float64)
    cav = np.asarray(is_cav, dtype=np.bool_)
    linked_ = np.ones(n, bool) if linked is None else np.asarray(linked, dtype=np.bool_)
    cut_ = np.zeros(n, bool) if cut is None else np.asarray(cut, dtype=np.bool_)
    if state.link_head is None:
        state.link_head = np.zeros(n, bool)
    # platoon sizes by id, room for a new platoon per vehicle (zeros again after the kernels)
    if state.sizes is None or state.sizes.size < state.next_platoon_id + n + 1:
        state.sizes = np.zeros(2 * (state.next_platoon_id + n + 1), np.int64)
    size = state.sizes
    error, may_join = np.empty(n), np.empty(n, bool)
    counter = np.array([state.next_platoon_id], np.int64)
    arrays = (state.role, state.platoon_id, state.join_since_s, state.retry_at_s, state.link_head)
    kernel(_splits_joins, compiled)(
        *arrays,
        cav,
        ahead,
        cut_,
        spacing,
        speed,
        h,
        linked_,
        params,
        _ROLES,
        counter,
        size,
        error,
        may_join,
    )
    near = np.flatnonzero(may_join)  # the catch-up reach only where it can matter
    if near.size and rules.join_reach_check:
        reach = join_reach_m(
            speed[near],
            np.asarray(ahead_speed_mps, dtype=np.float64)[near],
            model,
            None if time_gap_s is None else h[near],
            compiled,
        )
        may_join[near] = error[near] <= reach
    kernel(_candidates, compiled)(
        *arrays, cav, ahead, cut_, linked_, params, _ROLES, counter, size, may_join
    )
    state.next_platoon_id = int(counter[0])


#: the role codes, passed to the kernels (a compiled kernel would freeze a global's value)
_ROLES = np.array([int(r) for r in Role], np.int64)  # NONE, LEADER, FOLLOWER, JOINING


def _splits_joins(
    role: Any,
    pid: Any,
    join_since: Any,
    retry_at: Any,
    head: Any,
    is_cav: Any,
    ahead: Any,
    cut: Any,
    spacing: Any,
    speed: Any,
    h: Any,
    linked: Any,
    params: Any,
    roles: Any,
    counter: Any,
    size: Any,
    error: Any,
    may_join: Any,
) -> None:
    """Splits, then joins completed or timed out (in place; `counter[0]`: the next platoon
    id); then each vehicle's eq 11 error (inf for non-CAVs), the platoon sizes and whether it
    may try to join the platoon ahead, before the catch-up reach."""
    now, sj, tol, catchup_max, join_range, max_size, retry = (
        params[0],
        params[1],
        params[2],
        params[3],
        params[4],
        params[5],
        params[6],
    )
    none, leader, follower, joining = roles[0], roles[1], roles[2], roles[3]
    n = len(role)
    # Splits: members whose vehicle ahead is not of their platoon (as at the start), or whose
    # link degraded; one at a time, front first, each on the state the previous ones left.
    split = np.zeros(n, np.bool_)
    for i in range(n):
        ahead_pid = pid[ahead[i]] if ahead[i] >= 0 else -1
        member = role[i] == follower or role[i] == joining
        split[i] = member and (ahead_pid != pid[i] or not linked[i])
    for i in range(n):
        if not split[i]:
            continue
        old = pid[i]
        head[i] = cut[i]  # cut off at a link end: it heads the new platoon
        if role[i] == joining:  # the target left: give up, lead alone
            role[i], pid[i] = leader, counter[0]
            counter[0] += 1
            retry_at[i] = now + retry
            continue
        leader_left = True
        for q in range(n):
            if pid[q] == old and role[q] == leader:
                leader_left = False
                break
        new = old
        if not leader_left:
            new = counter[0]
            counter[0] += 1
        role[i], pid[i] = leader, new
        j = i + 1  # the members behind, in lane order, stay together
        while j < n and ahead[j] == j - 1 and pid[j] == old and role[j] != leader:
            pid[j] = new
            j += 1
    # Joiners: joined (eq 11 within the tolerance), or timed out.
    for i in range(n):
        error[i] = spacing[i] - sj - h[i] * speed[i] if is_cav[i] else math.inf
        if role[i] == joining:
            if abs(error[i]) <= tol:  # (a joiner is never a head: joining clears it)
                role[i] = follower
            elif now - join_since[i] > catchup_max:
                role[i], pid[i] = leader, counter[0]
                counter[0] += 1
                retry_at[i] = now + retry
    # Candidates: new CAVs and leaders of one, behind a CAV of a platoon with room, in range.
    for i in range(n):
        if pid[i] > 0:
            size[pid[i]] += 1
    for i in range(n):
        alone = role[i] == leader and size[pid[i]] == 1
        fresh = is_cav[i] and role[i] == none
        j = max(ahead[i], 0)
        may_join[i] = (
            (fresh or alone)
            and linked[i]
            and ahead[i] >= 0
            and is_cav[j]
            and role[j] != none
            and spacing[i] <= join_range
            and size[pid[j]] < max_size
        )


def _candidates(
    role: Any,
    pid: Any,
    join_since: Any,
    retry_at: Any,
    head: Any,
    is_cav: Any,
    ahead: Any,
    cut: Any,
    linked: Any,
    params: Any,
    roles: Any,
    counter: Any,
    size: Any,
    may_join: Any,
) -> None:
    """New CAVs and leaders of one (after their retry wait) join the platoon ahead if they may
    and it still has room, front first; a new CAV that may not leads a platoon of its own. Then
    who still heads a platoon cut at a link end."""
    now, max_size = params[0], params[5]
    none, leader, joining = roles[0], roles[1], roles[3]
    n = len(role)
    go = np.zeros(n, np.bool_)
    for i in range(n):  # who tries, as the state stands now
        alone = role[i] == leader and size[pid[i]] == 1
        fresh = is_cav[i] and role[i] == none
        go[i] = fresh or (alone and may_join[i] and now >= retry_at[i])
    for i in range(n):
        if not go[i]:
            continue
        j = ahead[i]
        target = pid[j] if j >= 0 and is_cav[j] and role[j] != none else 0
        if target > 0 and may_join[i] and size[target] < max_size:
            if pid[i] > 0:
                size[pid[i]] -= 1
            role[i], pid[i], head[i] = joining, target, False
            join_since[i] = now
            size[target] += 1
        elif role[i] == none:
            role[i], pid[i], head[i] = leader, counter[0], False
            counter[0] += 1
            size[pid[i]] = 1
    for i in range(n):  # a head leads, linked, behind its link's cut or a CAV of a platoon
        if head[i]:
            j = max(ahead[i], 0)
            behind = cut[i] or (ahead[i] >= 0 and is_cav[j] and role[j] != none)
            head[i] = role[i] == leader and linked[i] and behind
    for i in range(n):  # the sizes are exact counts: the ids in the lane are all that is set
        size[pid[i]] = 0
