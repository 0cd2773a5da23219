"""Dynamic platoon formation (paper p. 9): join by catch-up, lead on time-out, split on loss.

A pure function over the vehicles of one lane ordered front to back, so the embedded engine and the
coordinator node apply the same rules. Rules, all parameters in `Platooning`:
- a CAV not in a platoon of two or more (new, or leading alone) joins the platoon of the CAV just
  ahead if that one is within `join_range_m`, its platoon has room (`max_size`, joiners count),
  and the catch-up can succeed within `catchup_max_s` (`join_reach_m`: otherwise far or slow
  CAVs would start joins doomed to time out, each a burst of throttle for nothing);
- a joiner may drive at `catchup_speed_factor` v_f; within `join_tolerance_m` of its desired
  spacing it is a follower; after `catchup_max_s` it leads a new platoon of its own and waits as
  long again before it tries to join once more;
- a member whose vehicle ahead is no longer of its platoon (the leader left the road, a car cut in)
  or whose V2V link to it has degraded (`linked`, `platoon.behaviour.degradation`) splits off:
  it and the members behind it keep the old id if the old platoon has lost its leader, else they
  take a new id, with the split-off member as leader; a degraded CAV joins no one until its
  link has recovered.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from platoon.behaviour.controller import spacing_error_m as eq11_spacing_error_m
from platoon.model.dynamics import throttle_accel_mps2
from platoon.model.params import Model
from platoon.types import Role, controlled_mask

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
    two; -inf where v_c <= v_a.
    """
    rules, ctrl, road = model.platooning, model.controller, model.road
    v = np.asarray(speed_mps, dtype=np.float64)
    va = np.asarray(ahead_speed_mps, dtype=np.float64)
    vc = rules.catchup_speed_factor * road.free_speed_mps
    lam, h, tol, t_max = (
        ctrl.gain_per_s,
        ctrl.time_gap_s if time_gap_s is None else time_gap_s,
        rules.join_tolerance_m,
        rules.catchup_max_s,
    )
    u = np.minimum(v, vc)
    accel = np.maximum(throttle_accel_mps2(u, model.vehicle, road), 0.1)
    dv = vc - va
    e1 = np.maximum(dv / lam, tol)
    t1 = (vc - u) / accel
    d1 = (vc * vc - u * u) / (2.0 * accel) - va * t1
    t3 = np.log(e1 / tol) / lam
    speed_up = h * dv + d1 + e1 + dv * (t_max - t1 - t3) + h * (va - v)
    # Or, if it need not reach v_c: speed up, then ease off under eq 13 (decay from e_b).
    t_b = np.log(np.maximum(accel * h / lam, tol) / tol) / lam
    ease = np.maximum(t_max - t_b, 0.0)
    short = np.where(u + accel * ease / 2.0 <= vc, accel * ease * ease / 4.0, -np.inf)
    return np.where(dv > 0.0, np.maximum(speed_up, short), -np.inf)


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
) -> None:
    """Apply the formation rules once; `ahead[i]` is the index of the vehicle ahead or -1
    (`spacing_m` and `ahead_speed_mps` then FAR_SPACING_M and the own speed); `time_gap_s` is
    each vehicle's h_des where the fleet is heterogeneous (else the model's); `linked` marks
    the CAVs in cooperative link mode (None: all)."""
    rules = model.platooning
    h = model.controller.time_gap_s if time_gap_s is None else time_gap_s
    # Eq 11 of every CAV (inf for the others), as the join rule reads it.
    spacing_error_m = np.where(
        is_cav, eq11_spacing_error_m(spacing_m, speed_mps, model.road.jam_spacing_m, h), np.inf
    )
    role, pid = state.role, state.platoon_id
    has_ahead = ahead >= 0
    ahead_pid = np.where(has_ahead, pid[np.maximum(ahead, 0)], -1)
    member = controlled_mask(role)
    unlinked = np.zeros(role.size, bool) if linked is None else ~linked

    # Splits: members whose vehicle ahead is not of their platoon, or whose link degraded.
    for i in np.flatnonzero(member & ((ahead_pid != pid) | unlinked)):
        old = pid[i]
        if role[i] == Role.JOINING:  # the target left: give up, lead alone
            role[i], pid[i] = Role.LEADER, state.new_platoon()
            state.retry_at_s[i] = now_s + rules.catchup_max_s
            continue
        leader_left = not np.any((pid == old) & (role == Role.LEADER))
        new = old if leader_left else state.new_platoon()
        role[i] = Role.LEADER
        pid[i] = new
        j = i + 1  # the members behind, in lane order, stay together
        while j < len(pid) and ahead[j] == j - 1 and pid[j] == old and role[j] != Role.LEADER:
            pid[j] = new
            j += 1

    # Joiners: joined, or timed out.
    joining = role == Role.JOINING
    joined = joining & (np.abs(spacing_error_m) <= rules.join_tolerance_m)
    role[joined] = Role.FOLLOWER
    for i in np.flatnonzero(
        joining & ~joined & (now_s - state.join_since_s > rules.catchup_max_s)
    ):
        role[i], pid[i] = Role.LEADER, state.new_platoon()
        state.retry_at_s[i] = now_s + rules.catchup_max_s

    # Candidates: new CAVs, and leaders of one that may try again.
    size = np.bincount(pid[pid > 0], minlength=state.next_platoon_id)
    alone = (role == Role.LEADER) & (size[pid] == 1)
    fresh = is_cav & (role == Role.NONE)
    j_all = np.maximum(ahead, 0)
    may_join = (
        (fresh | alone)
        & ~unlinked
        & has_ahead
        & is_cav[j_all]
        & (role[j_all] != Role.NONE)
        & (spacing_m <= rules.join_range_m)
        & (size[pid[j_all]] < rules.max_size)
    )
    near = np.flatnonzero(may_join)  # the catch-up reach only where it can matter
    reach = join_reach_m(
        speed_mps[near],
        ahead_speed_mps[near],
        model,
        None if time_gap_s is None else time_gap_s[near],
    )
    may_join[near] = spacing_error_m[near] <= reach
    for i in np.flatnonzero(fresh | (alone & may_join & (now_s >= state.retry_at_s))):
        j = ahead[i]
        target = pid[j] if j >= 0 and is_cav[j] and role[j] != Role.NONE else 0
        if target > 0 and may_join[i] and size[target] < rules.max_size:
            if pid[i] > 0:
                size[pid[i]] -= 1
            role[i], pid[i] = Role.JOINING, target
            state.join_since_s[i] = now_s
            size[target] += 1
        elif role[i] == Role.NONE:
            role[i], pid[i] = Role.LEADER, state.new_platoon()
            size = np.append(size, 1) if pid[i] >= len(size) else size
            size[pid[i]] = 1
