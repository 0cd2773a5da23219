"""The vehicles on the road as columns sorted by (lane, position), and what each sees ahead.

A vehicle's leader is the next entry of its lane, so every per-step operation is vectorised.
The engine owns the columns; lane-change and merging models read them and change lanes in them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from platoon.behaviour.guard import FAR_SPACING_M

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
    v = np.asarray(s["speed_mps"], dtype=np.float64)
    a = np.asarray(s["accel_mps2"], dtype=np.float64)
    lane = np.asarray(s["lane"], dtype=np.int64)
    n = x.size
    if n == 0:
        empty = np.zeros(0)
        return Neighbours(np.zeros(0, np.int64), empty, empty, empty, empty, np.zeros(0, np.int64))
    # The next entry is the leader, except for the last vehicle of each lane (shifted slices
    # and a few writes at the lane ends: the same values as a masked choice, without its cost).
    last = np.append(np.flatnonzero(lane[1:] != lane[:-1]), n - 1)
    leader = np.arange(1, n + 1, dtype=np.int64)
    leader[last] = -1
    spacing = np.empty(n)
    spacing[:-1] = x[1:] - x[:-1]
    spacing[last] = FAR_SPACING_M
    ahead_v = np.empty(n)
    ahead_v[:-1] = v[1:]
    ahead_v[last] = v[last]
    ahead_a = np.empty(n)
    ahead_a[:-1] = a[1:]
    ahead_a[last] = 0.0
    gap = np.empty(n)
    length = np.asarray(s["length_m"], dtype=np.float64)
    gap[:-1] = x[1:] - length[1:] - x[:-1]
    gap[last] = np.inf
    wall = last[lane[last] < 0]  # the first vehicle of an acceleration lane: its end
    if wall.size:
        spacing[wall] = ramp_end_m[-lane[wall] - 1] - x[wall]
        ahead_v[wall] = 0.0
        ahead_a[wall] = 0.0
    return Neighbours(leader, spacing, ahead_v, ahead_a, gap, np.full(n, -1, np.int64))
