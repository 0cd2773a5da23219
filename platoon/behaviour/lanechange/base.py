"""Lane changing: MOBIL (Kesting, Treiber & Helbing 2007) with the project's no-collision test.

Incentive (Kesting, Treiber, Helbing, "General lane-changing model MOBIL for car-following
models", TRR 1999, 2007, eq 2, the symmetric rule; the keep-right bias as in Treiber & Kesting,
*Traffic Flow Dynamics*, 2013, s 14.4): a vehicle c changes to the adjacent lane when

    a_c' - a_c + p [(a_n' - a_n) + (a_o' - a_o)] > da_th + bias

with c's acceleration a_c now and a_c' after the change, n the new follower, o the old follower,
p the politeness; bias = +da_bias for a move to the left and -da_bias for one to the right (keep
right). All accelerations are what `MotionPlanner.accel` gives in each configuration, so the same
bounds (eqs 5-10, the guard) apply.

Safety (all must hold, else no change):
- MOBIL's own: the new follower's acceleration after the change is >= -b_safe (KTH 2007 eq 1);
- the project's invariant: after the change, the changer behind its new leader and the new
  follower behind the changer can still brake fully without collision, i.e. the no-collision
  guard still admits full braking: safe_speed_mps(v, s, v_lead) >= max(v - B dt, 0), which is
  v^2 <= v_lead^2 + 2 B (s - s_j) for v >= B dt and a little stricter below;
- a minimum bumper gap to both.

Mandatory changes (merge from an acceleration lane, move right for an exit, and with dedicated
platooning lanes a CAV towards them) skip the incentive but never the safety criterion. A merge
that finds no gap is helped by cooperative yielding (Hidas 2005, `lanechange.merging`): a lane-0
vehicle behind takes the merging vehicle as a virtual leader until the gap passes these tests.
At most one change per vehicle per step; no two vehicles into the same gap (`resolve_conflicts`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from platoon.behaviour.planner import FleetPlanner
from platoon.model.params import Model
from platoon.road.corridor import Corridor
from platoon.road.traffic import Columns, Neighbours

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class LaneChange:
    """MOBIL parameters and the project's additions.

    Typical values from Treiber's MOBIL page (mtreiber.de, "The Lane-Change Model MOBIL"):
    p in (0, 0.5] "realistic", b_safe 4 m/s^2, da_th 0.2 m/s^2, bias 0.2 m/s^2.
    """

    politeness: float = 0.25  #: p [assumed, within the source's realistic (0, 0.5]]
    threshold_mps2: float = 0.2  #: da_th [source]
    bias_right_mps2: float = 0.2  #: da_bias, keep-right [source]
    safe_decel_mps2: float = 4.0  #: b_safe [source]
    #: MOBIL's accelerations are `MotionPlanner.accel` over this horizon rather than one step:
    #: the RPA is a speed law, and over 0.1 s any shortfall from the steady-state speed reads as
    #: full throttle (and any excess as coasting), which makes every comparison bang-bang and
    #: vehicles hop lanes at every chance [assumed]
    horizon_s: float = 2.0
    min_gap_m: float = 2.0  #: minimum bumper gap to the new leader and follower [assumed]
    min_interval_s: float = 3.0  #: a vehicle changes lanes at most this often [assumed]
    #: a vehicle weighs a discretionary change this often (staggered by id); mandatory ones are
    #: tried every step [assumed; keeps the per-step work small]
    check_interval_s: float = 1.0
    #: a vehicle in lane k must move right for its exit from (k + 1) x this before the diverge
    #: (and not move left from (k + 2) x this) [assumed]
    exit_lookahead_m_per_lane: float = 300.0
    merge_after_m: float = 10.0  #: an on-ramp vehicle may merge once this far along [assumed]
    #: a vehicle that must move right for its exit and finds no safe gap keeps (by coasting) this
    #: much below the target lane's vehicle behind it (else ahead of it), so that it drifts back
    #: along the target lane to the next gap; a larger difference would need a longer gap behind
    #: (v_n^2 - v_c^2 <= 2 B (s - s_j)) than 0.6 s platoons have [assumed]
    seek_speed_delta_mps: float = 1.0
    #: cooperative merging (Hidas 2005, see `merging.CooperativeMerging`): a lane-0
    #: vehicle yields to an on-ramp vehicle that has not merged yet; the yielder is the nearest
    #: of this many lane-0 vehicles behind it that can do so safely (0: no yielding) [assumed]
    yield_lookback: int = 3
    #: the lane-change model, by its name in `LANE_CHANGE_MODELS`
    model: str = "mobil"
    #: the merging model, by its name in `MERGE_MODELS` ("none": no yielding)
    merging: str = "cooperative"
    #: how CAVs treat the platooning lanes. "free", the paper's reading (p. 10: platooning "is
    #: activated" on the configuration's lanes): CAVs enter and change lanes by this model like
    #: everyone else, platoon while on those lanes and drive as class 1 elsewhere. "dedicated":
    #: CAVs enter on, move to and keep to them (the project's earlier policy) [option]
    cav_lanes: str = "free"
    #: a CAV's added incentive (m/s^2) to move into the platooning lanes, and the same against
    #: leaving them (0: none, as the paper states none) [option]
    platooning_lane_bias_mps2: float = 0.0

    @property
    def dedicated(self) -> bool:
        """CAVs are held to the platooning lanes (`cav_lanes` "dedicated")."""
        return self.cav_lanes == "dedicated"


#: the values of `LaneChange.cav_lanes`, the default first
CAV_LANES = ("free", "dedicated")


def mobil_incentive_mps2(
    a_c: ArrayLike,
    a_c_new: ArrayLike,
    a_n: ArrayLike,
    a_n_new: ArrayLike,
    a_o: ArrayLike,
    a_o_new: ArrayLike,
    politeness: float,
) -> FloatArray:
    """KTH 2007 eq 2, left side: a_c' - a_c + p [(a_n' - a_n) + (a_o' - a_o)] (m/s^2).

    Pass a_n = a_n' (a_o = a_o') where there is no new (old) follower.
    """
    own = np.asarray(a_c_new, dtype=np.float64) - np.asarray(a_c, dtype=np.float64)
    new_f = np.asarray(a_n_new, dtype=np.float64) - np.asarray(a_n, dtype=np.float64)
    old_f = np.asarray(a_o_new, dtype=np.float64) - np.asarray(a_o, dtype=np.float64)
    return own + politeness * (new_f + old_f)


def wants_change(incentive_mps2: ArrayLike, to_left: ArrayLike, params: LaneChange) -> BoolArray:
    """KTH 2007 eq 2 with the keep-right bias: incentive > da_th + (+bias left, -bias right)."""
    bias = np.where(np.asarray(to_left, bool), params.bias_right_mps2, -params.bias_right_mps2)
    return np.asarray(np.asarray(incentive_mps2) > params.threshold_mps2 + bias, dtype=bool)


def resolve_conflicts(
    gap_id: IntArray, mandatory: BoolArray, incentive_mps2: FloatArray, vehicle_id: IntArray
) -> BoolArray:
    """Of the requests for each gap, keep one: mandatory first, then the larger incentive, then
    the smaller vehicle id (deterministic). Returns a mask over the requests."""
    if gap_id.size == 0:
        return np.zeros(0, bool)
    order = np.lexsort((vehicle_id, -incentive_mps2, ~mandatory, gap_id))
    first = np.ones(order.size, bool)
    first[1:] = gap_id[order][1:] != gap_id[order][:-1]
    keep = np.zeros(gap_id.size, bool)
    keep[order[first]] = True
    return keep


@dataclass(frozen=True)
class LaneContext:
    """What a lane-change or merging model may use besides the vehicle table: the road, the
    run's model, the motion planners (one step, and MOBIL's horizon) and the platooning lanes."""

    corridor: Corridor
    model: Model
    params: LaneChange
    planner: FleetPlanner  #: the motion model over one step
    horizon_planner: FleetPlanner  #: the same over `params.horizon_s` (MOBIL's accelerations)
    platoon_lanes: tuple[int, ...]
    catchup_speed_mps: float

    @property
    def brake_mps2(self) -> float:
        """B = -a_min, the braking limit the guard assumes."""
        return -self.planner.min_accel_mps2


class LaneChangeModel(Protocol):
    """Decides and applies lane changes in the table (`s["lane"]`, and whatever else it keeps:
    `last_change_s`, `seek_cap_mps`; a CAV that changes lanes leaves its platoon)."""

    def change_lanes(
        self, s: Columns, nb: Neighbours, ctx: LaneContext, now_s: float, step: int
    ) -> int:
        """Apply this step's changes; how many vehicles changed lanes."""
        ...


class MergeModel(Protocol):
    """How main-lane vehicles treat the on-ramp vehicles that have not merged yet."""

    yields: int  #: vehicle-steps in which a main-lane vehicle yielded

    def yield_to_mergers(self, s: Columns, nb: Neighbours, ctx: LaneContext) -> Neighbours:
        """The view with each yielder's virtual leader where it binds harder."""
        ...
