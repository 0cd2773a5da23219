"""The vehicles on the road as columns sorted by (lane, position), and what each sees ahead.

A vehicle's leader is the next entry of its lane, so what each vehicle sees ahead is one pass over
the table (a compiled kernel, `platoon.model.jit`).
The engine owns the columns; lane-change and merging models read them and change lanes in them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoon.behaviour.guard import FAR_SPACING_M
from platoon.model.jit import compiled

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: The engine's vehicle table: one array per column, all in (lane, position) order.
Columns = dict[str, np.ndarray]


@dataclass
class Neighbours:
    """What each vehicle (table order) sees ahead in its lane at time t: a step's view."""

    leader: IntArray  #: index of the vehicle ahead, -1 for none (or the ramp end)
    spacing_m: FloatArray  #: front to front; FAR_SPACING_M for none
    ahead_speed_mps: FloatArray  #: own speed for none, 0 for the ramp end
    ahead_accel_mps2: FloatArray
    gap_m: FloatArray  #: bumper gap to the vehicle ahead, inf for none
    #: the on-ramp vehicle a lane-0 vehicle yields to (its virtual leader: spacing_m,
    #: ahead_speed_mps and ahead_accel_mps2 are then that vehicle's), -1 for none
    yields_to: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    #: speed an incident imposes (inf where none); None: no incident is on
    hold_speed_mps: FloatArray | None = None
    #: with drivetrain lags or delays: each vehicle's virtual speed and how far it goes while
    #: its pending commands act (`platoon.model.actuation`); None: every vehicle is ideal
    virtual_speed_mps: FloatArray | None = None
    virtual_advance_m: FloatArray | None = None


def neighbours(s: Columns, ramp_end_m: FloatArray) -> Neighbours:
    """Each vehicle's leader in its lane; the end of an acceleration lane is a stopped obstacle
    for the first vehicle on it (it must merge or wait there)."""
    x = np.asarray(s["position_m"], dtype=np.float64)
    n = x.size
    leader, yields_to = np.empty(n, np.int64), np.full(n, -1, np.int64)
    spacing, ahead_v, ahead_a, gap = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    compiled(_ahead)(
        x,
        np.asarray(s["speed_mps"], dtype=np.float64),
        np.asarray(s["accel_mps2"], dtype=np.float64),
        np.asarray(s["length_m"], dtype=np.float64),
        np.asarray(s["lane"], dtype=np.int64),
        np.asarray(ramp_end_m, dtype=np.float64),
        FAR_SPACING_M,
        leader,
        spacing,
        ahead_v,
        ahead_a,
        gap,
    )
    return Neighbours(leader, spacing, ahead_v, ahead_a, gap, yields_to)


def _ahead(
    x: Any,
    v: Any,
    a: Any,
    length: Any,
    lane: Any,
    ramp_end: Any,
    far: float,
    leader: Any,
    spacing: Any,
    ahead_v: Any,
    ahead_a: Any,
    gap: Any,
) -> None:
    """The next entry of the lane is the leader (front to front spacing, bumper gap); the last
    of a lane has none (FAR_SPACING_M, its own speed, no acceleration, an infinite gap), unless
    it is on an acceleration lane, whose end it sees as a stopped obstacle."""
    n = len(x)
    for q in range(n):
        if q + 1 < n and lane[q + 1] == lane[q]:
            leader[q] = q + 1
            spacing[q] = x[q + 1] - x[q]
            ahead_v[q], ahead_a[q] = v[q + 1], a[q + 1]
            gap[q] = x[q + 1] - length[q + 1] - x[q]
        elif lane[q] < 0:  # the first vehicle of an acceleration lane: its end
            leader[q], gap[q] = -1, math.inf
            spacing[q] = ramp_end[-lane[q] - 1] - x[q]
            ahead_v[q], ahead_a[q] = 0.0, 0.0
        else:
            leader[q], spacing[q], ahead_v[q], ahead_a[q], gap[q] = -1, far, v[q], 0.0, math.inf


def is_sorted(lane: IntArray, position_m: FloatArray) -> bool:
    """The table is in (lane, position) order (ties in position keep their order)."""
    return bool(compiled(_in_order)(lane, position_m))


def _in_order(lane: Any, x: Any) -> bool:
    for q in range(len(x) - 1):
        if not (lane[q + 1] > lane[q] or (lane[q + 1] == lane[q] and x[q + 1] >= x[q])):
            return False
    return True


def sorted_order(lane: IntArray, position_m: FloatArray) -> IntArray:
    """np.lexsort((position_m, lane)), the permutation into (lane, position) order, for a table
    that is nearly in order (a few vehicles entered, changed lanes or overtook): a stable
    insertion sort, linear in the rows and the entries they pass; past a budget of passes
    (a table far from order) numpy's lexsort."""
    order = np.empty(lane.size, np.int64)
    if compiled(_insertion_order)(lane, position_m, 16 * lane.size + 64, order):
        return order
    return np.lexsort((position_m, lane))


def _insertion_order(lane: Any, x: Any, budget: int, order: Any) -> bool:
    """Stable insertion sort of the rows by (lane, position) into `order`: an entry moves past
    the ones strictly after it only, so equal keys keep their order (as lexsort's). False if
    more than `budget` moves would be needed."""
    n = len(x)
    for i in range(n):
        order[i] = i
    moves = 0
    for i in range(1, n):
        t = order[i]
        j = i
        while j > 0:
            p = order[j - 1]
            if lane[p] > lane[t] or (lane[p] == lane[t] and x[p] > x[t]):
                order[j] = p
                j -= 1
                moves += 1
            else:
                break
        order[j] = t
        if moves > budget:
            return False
    return True
