"""The multi-lane embedded engine: a freeway corridor with ramps, mixed traffic, platoons per lane.

Like `platoon.sim.Simulation` (fixed step, seeded, Jacobi step from the state at t) but on a
`Corridor`: vehicles enter at their origin (corridor start, one per lane per step, or an on-ramp's
acceleration lane) when there is room, change lanes by MOBIL (`platoon.lanechange`), drive by
`MotionPlanner`, form platoons by `update_formation` lane by lane on the platooning lanes of the
policy, and leave at their destination (an off-ramp, from lane 0, or the corridor end), where
travel time, delay (eq 18), fuel (VT-CPFM) and class are booked.

One step, all decisions from the state at time t:
1. arrivals queue at their origin; queue heads enter where there is room;
2. lane changes (at most one per vehicle, none two into one gap) take effect instantly; lane-0
   vehicles yield to the on-ramp vehicles that could not merge yet (cooperative merging, Hidas
   2005, `_yield_to_mergers`), so a saturated merge queues the main lanes, not the ramp;
3. formation on the platooning lanes (a platoon breaks at a link end in per-link mode);
4. `MotionPlanner.accel` for everyone, `integrate`, fuel and delay;
5. vehicles past their destination leave (one that is not in lane 0 at its diverge misses the
   exit and drives on to the corridor end); collisions are detected lane by lane.

State is kept in arrays sorted by (lane, position) (np.lexsort), so a vehicle's leader is the next
entry of the same lane and every per-step operation is vectorised; Python loops run only over
the vehicles that enter, change lanes, or change platoon roles.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from platoon.control import FAR_SPACING_M, MotionPlanner, integrate, spacing_error_m
from platoon.corridor import Arrivals, Corridor, OdFlow, draw_arrivals
from platoon.formation import FormationState, update_formation
from platoon.fuel import delay_increment_s, engine_power_kw, fuel_rate_lps, platoon_drag_ratio
from platoon.lanechange import (
    LaneChange,
    can_brake_fully,
    gap_is_safe,
    mobil_incentive_mps2,
    resolve_conflicts,
    wants_change,
)
from platoon.params import Model
from platoon.sim import TRAJECTORY_DTYPE as SINGLE_LANE_TRAJECTORY
from platoon.sim import ReportedState, apply_reported
from platoon.types import Role, VehicleClass

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: "Unlimited" platoon size, as an int that update_formation can compare with.
UNLIMITED = 10**9


class LanePolicy(StrEnum):
    """Where CAVs platoon (paper Table 2); CAVs move to these lanes and keep to them."""

    NONE = "none"  #: no platooning (the paper's baseline); CAVs drive as humans
    ALL = "all"  #: every main lane (configurations A, B)
    LEFTMOST_1 = "leftmost_1"  #: the leftmost lane (C, D)
    LEFTMOST_2 = "leftmost_2"  #: the two leftmost lanes (E)


@dataclass(frozen=True)
class PlatoonPolicy:
    """A platooning configuration of the paper (Table 2 and p. 10)."""

    lanes: LanePolicy = LanePolicy.LEFTMOST_2
    max_size: int | None = 22  #: vehicles per platoon (None: unlimited); overrides Model's
    per_link: bool = True  #: platoons break at link ends (B, D, E) or connect across links

    def platooning_lanes(self, lanes: int) -> tuple[int, ...]:
        """The main lanes (0 = rightmost) on which platoons may form."""
        if self.lanes is LanePolicy.NONE:
            return ()
        if self.lanes is LanePolicy.ALL:
            return tuple(range(lanes))
        k = 1 if self.lanes is LanePolicy.LEFTMOST_1 else 2
        return tuple(range(max(lanes - k, 0), lanes))


#: The paper's configurations A-E (Table 2) and its no-platooning baseline.
PAPER_CONFIGURATIONS: dict[str, PlatoonPolicy] = {
    "none": PlatoonPolicy(LanePolicy.NONE, None, False),
    "A": PlatoonPolicy(LanePolicy.ALL, None, False),
    "B": PlatoonPolicy(LanePolicy.ALL, 22, True),
    "C": PlatoonPolicy(LanePolicy.LEFTMOST_1, None, False),
    "D": PlatoonPolicy(LanePolicy.LEFTMOST_1, 22, True),
    "E": PlatoonPolicy(LanePolicy.LEFTMOST_2, 22, True),
}


@dataclass(frozen=True)
class CorridorConfig:
    """A complete multi-lane run."""

    model: Model = field(default_factory=Model)
    corridor: Corridor = field(default_factory=Corridor)
    od: tuple[OdFlow, ...] = (OdFlow("start", "end", 3600.0),)
    cav_share: float = 0.5  #: market penetration, 0..1
    poisson: bool = True  #: exponential headways per OD pair (else uniform)
    demand_until_s: float = float("inf")  #: no arrivals after this
    duration_s: float = 600.0
    seed: int = 1
    policy: PlatoonPolicy = field(default_factory=PlatoonPolicy)
    lane_change: LaneChange = field(default_factory=LaneChange)
    record_trajectories: bool = False


TRIP_DTYPE = np.dtype(
    [
        ("vehicle_id", np.int64),
        ("vehicle_class", np.int64),
        ("origin", np.int64),  #: index into Corridor.origins
        ("destination", np.int64),  #: index into Corridor.destinations (the planned one)
        ("entry_time_s", np.float64),
        ("exit_time_s", np.float64),
        ("travel_time_s", np.float64),
        ("delay_s", np.float64),
        ("fuel_l", np.float64),  #: with the drag reduction if `fuel.drag_reduction` is on
        ("fuel_drag_on_l", np.float64),  #: with the drag reduction whatever the switch says
        ("entry_wait_s", np.float64),
        ("distance_m", np.float64),
        ("missed_exit", np.bool_),
    ]
)

TRAJECTORY_DTYPE = np.dtype(  # the single-lane engine's rows, with the lane
    [*SINGLE_LANE_TRAJECTORY.descr[:3], ("lane", np.int64), *SINGLE_LANE_TRAJECTORY.descr[3:]]
)


@dataclass
class CorridorResult:
    """What a run produced."""

    trips: NDArray[np.void]  #: TRIP_DTYPE rows, one per vehicle that left
    trajectories: NDArray[np.void]  #: TRAJECTORY_DTYPE rows (state at t after lane changes and
    #: formation), if recorded
    collisions: int  #: new bumper contacts in a lane, plus overruns of an acceleration lane's end
    steps: int
    vehicle_updates: int
    arrived: int  #: demand arrivals so far (queued or entered)
    on_road_at_end: int
    queued_at_end: int
    min_gap_m: float  #: smallest bumper gap between consecutive vehicles of a lane
    lane_changes: int
    missed_exits: int


@dataclass
class Neighbours:
    """What each vehicle (sorted order) sees ahead in its lane at time t: a step's view."""

    leader: IntArray  #: index of the vehicle ahead, -1 for none (or the ramp end)
    spacing_m: FloatArray
    ahead_speed_mps: FloatArray
    ahead_accel_mps2: FloatArray
    gap_m: FloatArray  #: bumper gap to the vehicle ahead, inf for none
    #: the on-ramp vehicle a lane-0 vehicle yields to (its virtual leader: spacing_m,
    #: ahead_speed_mps and ahead_accel_mps2 are then that vehicle's), -1 for none
    yields_to: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))


class CorridorSimulation:
    """A multi-lane corridor run; `step()` advances one fixed step, `run()` to the end."""

    _FLOATS = (
        "position_m",
        "speed_mps",
        "accel_mps2",
        "length_m",
        "entry_position_m",
        "entry_time_s",
        "arrival_time_s",
        "delay_s",
        "fuel_l",
        "fuel_drag_on_l",
        "join_since_s",
        "retry_at_s",
        "last_change_s",
        "seek_cap_mps",
    )
    _INTS = ("vehicle_id", "vehicle_class", "lane", "origin", "destination", "role", "platoon_id")
    _BOOLS = ("missed_exit", "in_contact")

    def __init__(self, config: CorridorConfig) -> None:
        self.config = config
        policy = config.policy
        max_size = UNLIMITED if policy.max_size is None else policy.max_size
        self.model = replace(
            config.model, platooning=replace(config.model.platooning, max_size=max_size)
        )
        self.corridor = config.corridor
        self.planner = MotionPlanner(self.model)
        #: the same motion model over MOBIL's horizon, for the lane-change accelerations
        horizon_s = config.lane_change.horizon_s
        self.mobil_planner = MotionPlanner(replace(self.model, step_s=horizon_s))
        self.brake_mps2 = -self.planner.min_accel_mps2
        self.platoon_lanes = policy.platooning_lanes(self.corridor.lanes)
        self.step_index = 0
        self.collisions = 0
        self.min_gap_m = np.inf
        self.lane_changes = 0
        self.missed_exits = 0
        self.yields = 0  #: vehicle-steps in which a lane-0 vehicle yielded to a merging one
        #: (yielder ids, ramp vehicle ids) of the yields of the last step
        self._yield_pairs: tuple[IntArray, IntArray] = (np.zeros(0, np.int64),) * 2
        self._vehicle_updates = 0
        self._next_platoon_id = 1
        self._ramp_start = self.corridor.ramp_start_m
        self._ramp_end = self.corridor.ramp_end_m
        self._dest_x = self.corridor.destination_position_m
        self._end_dest = len(self.corridor.off_ramps)
        self._span_m = self.corridor.length_m + 1.0e4  # > any position: the composite sort key
        self._v: dict[str, np.ndarray] = {
            **{k: np.zeros(0) for k in self._FLOATS},
            **{k: np.zeros(0, np.int64) for k in self._INTS},
            **{k: np.zeros(0, bool) for k in self._BOOLS},
        }
        self.arrivals: Arrivals = draw_arrivals(
            self.corridor,
            config.od,
            config.cav_share,
            min(config.duration_s, config.demand_until_s),
            config.seed,
            config.poisson,
        )
        self._arrival_index = 0
        self._next_id = self.arrivals.time_s.size + 1  # ids 1..n are the planned arrivals
        self._queues: list[deque[int]] = [deque() for _ in self.corridor.origins]
        self._trips: list[
            tuple[int, int, int, int, float, float, float, float, float, float, float, float, bool]
        ] = []
        self._trajectory_chunks: list[NDArray[np.void]] = []

    # ---- state access -------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Sim time at the start of the next step."""
        return self.step_index * self.model.step_s

    @property
    def vehicles(self) -> dict[str, np.ndarray]:
        """Arrays of the vehicles on the road, sorted by (lane, position) (copies)."""
        return {k: a.copy() for k, a in self._v.items()}

    @property
    def catchup_speed_mps(self) -> float:
        """The speed a joiner may drive at."""
        return self.model.platooning.catchup_speed_factor * self.model.road.free_speed_mps

    def add_vehicles(
        self,
        lane: ArrayLike,
        position_m: ArrayLike,
        speed_mps: ArrayLike,
        vehicle_class: ArrayLike,
        destination: ArrayLike | None = None,
    ) -> IntArray:
        """Place vehicles (initial conditions, tests, benchmarks); returns their ids.

        The caller keeps them apart; `destination` defaults to the corridor end; their origin is
        the corridor start.
        """
        x = np.atleast_1d(np.asarray(position_m, dtype=np.float64))
        n = x.size
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        dest = self._end_dest if destination is None else destination
        self._append(
            {
                "position_m": x,
                "speed_mps": np.broadcast_to(np.asarray(speed_mps, np.float64), (n,)),
                "length_m": np.full(n, self.model.vehicle.length_m),
                "entry_position_m": x,
                "entry_time_s": np.full(n, self.time_s),
                "arrival_time_s": np.full(n, self.time_s),
                "last_change_s": np.full(n, -np.inf),
                "seek_cap_mps": np.full(n, np.inf),
                "vehicle_id": ids,
                "vehicle_class": np.broadcast_to(np.asarray(vehicle_class, np.int64), (n,)),
                "lane": np.broadcast_to(np.asarray(lane, np.int64), (n,)),
                "destination": np.broadcast_to(np.asarray(dest, np.int64), (n,)),
            }
        )
        self._sort()
        return ids

    # ---- one step -----------------------------------------------------------------------------
    def step(self) -> None:
        """Advance every vehicle by one step from the state at time t (the embedded engine)."""
        nb = self.begin_step()
        self.form_platoons(nb)
        self.finish_step(nb, self.plan(nb))

    def begin_step(self) -> Neighbours:
        """Let arrivals in and change lanes; what each vehicle sees ahead then is the state at t
        that the rest of the step's decisions use."""
        now = self.time_s
        self._arrive(now)
        self._insert(now)
        nb = self._neighbours()
        if self._change_lanes(nb, now):
            self._sort()
            nb = self._neighbours()
        return self._yield_to_mergers(nb)

    def plan(self, nb: Neighbours) -> FloatArray:
        """Every vehicle's constrained acceleration: humans and leaders by RPA, members and
        joiners by the controller (joiners capped at the catch-up speed)."""
        s, m = self._v, self.model
        role = s["role"]
        controlled = (role == Role.FOLLOWER) | (role == Role.JOINING)
        cap = np.where(role == Role.JOINING, self.catchup_speed_mps, m.road.free_speed_mps)
        cap = np.minimum(cap, s["seek_cap_mps"])
        return self.planner.accel(
            s["speed_mps"], nb.spacing_m, nb.ahead_speed_mps, nb.ahead_accel_mps2, controlled, cap
        ).accel_mps2

    def finish_step(
        self,
        nb: Neighbours,
        accel_mps2: FloatArray,
        reported: Mapping[int, ReportedState] | None = None,
    ) -> None:
        """Move every vehicle with `accel_mps2`, book fuel and delay, let vehicles leave, detect
        collisions.

        Vehicles in `reported` (the CAVs of a distributed run, by id) take the state, role and
        platoon they report for the end of the step, as in `Simulation.finish_step`.
        """
        m, s = self.model, self._v
        now, dt = self.time_s, m.step_s
        x, v = s["position_m"], s["speed_mps"]
        x_new, v_new, a_eff = integrate(x, v, accel_mps2, dt)
        if reported:
            apply_reported(
                reported, s["vehicle_id"], x_new, v_new, a_eff, s["role"], s["platoon_id"]
            )
        # Fuel with and without the drag reduction (it changes only the fuel booked, not the
        # motion), so one run gives both of a study's drag switches.
        drag = np.ones(x.size)
        if self.platoon_lanes and x.size:
            pid = s["platoon_id"]
            same_front = (nb.leader >= 0) & (pid > 0) & (pid == pid[np.maximum(nb.leader, 0)])
            same_rear = np.concatenate(([False], same_front[:-1]))
            rear_gap = np.concatenate(([np.inf], nb.gap_m[:-1]))
            drag = platoon_drag_ratio(
                nb.gap_m, same_front, rear_gap, same_rear, m.vehicle.length_m
            )
        rate_drag = fuel_rate_lps(engine_power_kw(v, a_eff, m.vehicle, m.road, drag), m.fuel)
        rate = (
            rate_drag
            if m.fuel.drag_reduction or not self.platoon_lanes  # no platoons: drag ratio 1
            else fuel_rate_lps(engine_power_kw(v, a_eff, m.vehicle, m.road), m.fuel)
        )
        s["fuel_l"] = s["fuel_l"] + rate * dt
        s["fuel_drag_on_l"] = s["fuel_drag_on_l"] + rate_drag * dt
        s["delay_s"] = s["delay_s"] + delay_increment_s(v, m.road.free_speed_mps, dt)
        if self.config.record_trajectories:
            role = s["role"]
            controlled = (role == Role.FOLLOWER) | (role == Role.JOINING)
            error = np.where(
                controlled,
                spacing_error_m(nb.spacing_m, v, m.road.jam_spacing_m, m.controller.time_gap_s),
                np.nan,
            )
            self._record(now, a_eff, nb.gap_m, error, rate)
        s["position_m"], s["speed_mps"], s["accel_mps2"] = x_new, v_new, a_eff
        self._vehicle_updates += x.size
        self.step_index += 1
        self._leave()
        self._sort()
        self._check_collisions()

    def run(self) -> CorridorResult:
        """Run to `duration_s`, or until the demand is over and everyone has left; return the
        trips and measures."""
        steps = round(self.config.duration_s / self.model.step_s)
        while self.step_index < steps and not self.finished:
            self.step()
        return self.result()

    def take_over(self, vehicle_id: int) -> bool:
        """Make a CAV a non-connected vehicle from now on (its node stopped answering)."""
        s = self._v
        hit = np.flatnonzero(s["vehicle_id"] == vehicle_id)
        if not hit.size or s["vehicle_class"][hit[0]] != VehicleClass.CAV:
            return False
        i = int(hit[0])
        s["vehicle_class"][i] = VehicleClass.HUMAN
        s["role"][i], s["platoon_id"][i] = Role.NONE, 0
        return True

    def queued_ids(self) -> list[int]:
        """Ids of the vehicles waiting at their origins once this step's arrivals are in (the
        ones that may enter at the coming step among them)."""
        self._arrive(self.time_s)
        return [k + 1 for q in self._queues for k in q]

    @property
    def finished(self) -> bool:
        """No more arrivals, nobody queued and nobody on the road: later steps change nothing."""
        return (
            self._arrival_index == self.arrivals.time_s.size
            and self._v["position_m"].size == 0
            and not any(self._queues)
        )

    def result(self) -> CorridorResult:
        """What has been produced so far."""
        traj = (
            np.concatenate(self._trajectory_chunks)
            if self._trajectory_chunks
            else np.zeros(0, TRAJECTORY_DTYPE)
        )
        return CorridorResult(
            trips=np.array(self._trips, dtype=TRIP_DTYPE),
            trajectories=traj,
            collisions=self.collisions,
            steps=self.step_index,
            vehicle_updates=self._vehicle_updates,
            arrived=self._arrival_index,
            on_road_at_end=int(self._v["position_m"].size),
            queued_at_end=sum(len(q) for q in self._queues),
            min_gap_m=float(self.min_gap_m),
            lane_changes=self.lane_changes,
            missed_exits=self.missed_exits,
        )

    # ---- state bookkeeping --------------------------------------------------------------------
    def _append(self, new: dict[str, np.ndarray]) -> None:
        """Append vehicles (fields not given start at zero / NONE / False)."""
        n = next(iter(new.values())).size
        for k, arr in self._v.items():
            add = new.get(k)
            self._v[k] = np.concatenate((arr, np.zeros(n, arr.dtype) if add is None else add))

    def _take(self, keep: NDArray[np.int64] | BoolArray) -> None:
        for k in self._v:
            self._v[k] = self._v[k][keep]

    def _sort(self) -> None:
        """Order by (lane, position): a vehicle's leader is then the next entry of its lane."""
        order = np.lexsort((self._v["position_m"], self._v["lane"]))
        if np.any(order != np.arange(order.size)):
            self._take(order)

    def _neighbours(self) -> Neighbours:
        """Each vehicle's leader in its lane; the end of an acceleration lane is a stopped
        obstacle for the first vehicle on it (it must merge or wait there)."""
        s = self._v
        x, v, a, lane = s["position_m"], s["speed_mps"], s["accel_mps2"], s["lane"]
        n = x.size
        idx = np.arange(n)
        has = np.zeros(n, bool)
        has[:-1] = lane[1:] == lane[:-1]
        leader = np.where(has, idx + 1, -1)
        j = np.minimum(idx + 1, max(n - 1, 0))
        spacing = np.where(has, x[j] - x, FAR_SPACING_M) if n else np.zeros(0)
        ahead_v = np.where(has, v[j], v) if n else np.zeros(0)
        ahead_a = np.where(has, a[j], 0.0) if n else np.zeros(0)
        gap = np.where(has, x[j] - s["length_m"][j] - x, np.inf) if n else np.zeros(0)
        wall = ~has & (lane < 0)
        if np.any(wall):
            spacing = np.where(wall, self._ramp_end[np.maximum(-lane - 1, 0)] - x, spacing)
            ahead_v = np.where(wall, 0.0, ahead_v)
            ahead_a = np.where(wall, 0.0, ahead_a)
        return Neighbours(leader, spacing, ahead_v, ahead_a, gap, np.full(n, -1, np.int64))

    # ---- demand -------------------------------------------------------------------------------
    def _arrive(self, now: float) -> None:
        """Queue the vehicles that arrive during this step at their origin."""
        end = now + self.model.step_s
        t = self.arrivals.time_s
        while self._arrival_index < t.size and t[self._arrival_index] < end:
            k = self._arrival_index
            self._queues[int(self.arrivals.origin[k])].append(k)
            self._arrival_index += 1

    def _entry_speed_mps(
        self, lane_rear: int, x0_m: float, desired_mps: float, wall_m: float
    ) -> float | None:
        """Speed for a vehicle entering at `x0_m` behind sorted index `lane_rear` (-1: none),
        or None without room: RPA steady state and the guard's invariant (it could stop behind
        the vehicle ahead braking as hard; for a ramp, before the ramp's end `wall_m`)."""
        m, s = self.model, self._v
        b = self.brake_mps2
        speed = desired_mps
        if wall_m < np.inf:
            speed = min(
                speed,
                float(np.sqrt(2.0 * b * max(wall_m - x0_m - m.road.jam_spacing_m, 0.0))) * 0.999,
            )
        if lane_rear >= 0:
            spacing = float(s["position_m"][lane_rear]) - x0_m
            room = spacing - m.road.jam_spacing_m
            if room < m.vehicle.length_m:
                return None
            ahead_v = float(s["speed_mps"][lane_rear])
            speed = min(
                speed,
                float(self.planner.road_van_aerde.speed_mps(spacing)),
                float(np.sqrt(ahead_v**2 + 2.0 * b * room)) * 0.999,
            )
        return speed if speed > 0.0 else None

    def _insert(self, now: float) -> None:
        """Queue heads enter: at the start one per lane per step, on a ramp one per step."""
        lanes = self._v["lane"]
        new: list[tuple[int, int, float, float]] = []  # (arrival k, lane, x, speed)
        c = self.corridor
        q0 = self._queues[0]
        free = list(range(c.lanes))
        while q0 and free:
            k = q0[0]
            options: dict[int, tuple[float, float]] = {}  # lane -> (speed, room)
            for lane in free:
                lo, hi = np.searchsorted(lanes, [lane, lane + 1])
                rear = int(lo) if hi > lo else -1
                speed = self._entry_speed_mps(rear, 0.0, self.model.road.free_speed_mps, np.inf)
                if speed is not None:
                    room = float(self._v["position_m"][rear]) if rear >= 0 else np.inf
                    options[lane] = (speed, room)
            if not options:
                break
            lane = self._entry_lane(k, options)
            new.append((k, lane, 0.0, options[lane][0]))
            free.remove(lane)
            q0.popleft()
        for r, ramp in enumerate(c.on_ramps):
            q = self._queues[r + 1]
            if not q:
                continue
            lane = c.on_ramp_lane(r)
            lo, hi = np.searchsorted(lanes, [lane, lane + 1])
            x0 = float(self._ramp_start[r])
            speed = self._entry_speed_mps(
                int(lo) if hi > lo else -1, x0, ramp.entry_speed_mps, float(self._ramp_end[r])
            )
            if speed is not None:
                new.append((q.popleft(), lane, x0, speed))
        if not new:
            return
        k_arr = np.array([e[0] for e in new], np.int64)
        x = np.array([e[2] for e in new])
        n = k_arr.size
        self._append(
            {
                "position_m": x,
                "speed_mps": np.array([e[3] for e in new]),
                "length_m": np.full(n, self.model.vehicle.length_m),
                "entry_position_m": x,
                "entry_time_s": np.full(n, now),
                "arrival_time_s": self.arrivals.time_s[k_arr],
                "last_change_s": np.full(n, -np.inf),
                "seek_cap_mps": np.full(n, np.inf),
                "vehicle_id": k_arr + 1,
                "vehicle_class": self.arrivals.vehicle_class[k_arr],
                "lane": np.array([e[1] for e in new], np.int64),
                "origin": self.arrivals.origin[k_arr],
                "destination": self.arrivals.destination[k_arr],
            }
        )
        self._sort()

    def _entry_lane(self, k: int, options: dict[int, tuple[float, float]]) -> int:
        """Lane for arrival k at the corridor start: an early exit enters on the right, a CAV on
        its platooning lanes, anyone else where there is most room (ties: the rightmost)."""
        dest = int(self.arrivals.destination[k])
        lanes = sorted(options)
        best = max(speed for speed, _ in options.values())
        near = [lane for lane in lanes if options[lane][0] >= best - 1.0]
        look = self.config.lane_change.exit_lookahead_m_per_lane
        if dest != self._end_dest and self._dest_x[dest] <= (self.corridor.lanes + 1) * look:
            return near[0]
        is_cav = self.arrivals.vehicle_class[k] == VehicleClass.CAV
        if is_cav and self.platoon_lanes:
            mine = [lane for lane in lanes if lane in self.platoon_lanes]
            if mine:
                return max(mine, key=lambda lane: (options[lane][1], lane))
        return max(lanes, key=lambda lane: (options[lane][1], -lane))

    # ---- lane changes -------------------------------------------------------------------------
    def _change_lanes(self, nb: Neighbours, now: float) -> bool:
        """MOBIL with mandatory merges, exits and CAV lane policy; apply the chosen changes."""
        s, m, lc, c = self._v, self.model, self.config.lane_change, self.corridor
        x, v, a, lane = s["position_m"], s["speed_mps"], s["accel_mps2"], s["lane"]
        n = x.size
        if n == 0 or (c.lanes == 1 and not c.on_ramps):
            return False
        role, pid, cls = s["role"], s["platoon_id"], s["vehicle_class"]
        v_f = m.road.free_speed_mps
        controlled = (role == Role.FOLLOWER) | (role == Role.JOINING)

        # Who may or must move, and where.
        dest = s["destination"]
        exiting = dest != self._end_dest
        to_go = self._dest_x[dest] - x
        look = lc.exit_lookahead_m_per_lane
        ramp = lane < 0
        ready = now - s["last_change_s"] >= lc.min_interval_s
        need_right = exiting & (lane > 0) & (to_go <= (lane + 1) * look)
        exit_zone = exiting & (to_go <= (lane + 2) * look)  # may drift right, not be held left
        no_left = exit_zone  # a move left would have to come back
        ramp_idx = np.maximum(-lane - 1, 0)
        merge = (
            ramp & (x - self._ramp_start[ramp_idx] >= lc.merge_after_m)
            if c.on_ramps
            else (np.zeros(n, bool))
        )
        low = min(self.platoon_lanes) if self.platoon_lanes else 0
        restricted = (cls == VehicleClass.CAV) & bool(self.platoon_lanes) & ~exit_zone
        cav_in = restricted & (lane >= 0) & (lane < low)
        size = np.bincount(pid, minlength=self._next_platoon_id)
        in_platoon = controlled | ((role == Role.LEADER) & (size[pid] >= 2))
        every = max(round(lc.check_interval_s / m.step_s), 1)
        turn = (s["vehicle_id"] + self.step_index) % every == 0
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
            return False
        to_left = np.concatenate((np.ones(rows_l.size, bool), np.zeros(rows_r.size, bool)))
        mandatory = np.concatenate((mand_left[rows_l], mand_right[rows_r]))
        target = np.where(to_left, np.where(ramp[i], 0, lane[i] + 1), lane[i] - 1)

        # New leader and follower in the target lane: search the (lane, position) order.
        n_ramps = len(c.on_ramps)
        key = (lane + n_ramps) * self._span_m + x
        j = np.searchsorted(key, (target + n_ramps) * self._span_m + x[i], side="left")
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
                sp = np.where(~has & wall, self._ramp_end[ramp_idx[w]] - x[w], sp)
            av = np.where(has, v[ld], np.where(wall, 0.0, v[w]))
            aa = np.where(has, a[ld], 0.0)
            return sp, av, aa

        # Accelerations now (MOBIL's horizon) of the changers and their old and new followers.
        need = np.unique(np.concatenate((i, nf[nf >= 0], of[of >= 0])))
        a_now = np.zeros(n)
        a_now[need] = self.mobil_planner.accel(
            v[need],
            nb.spacing_m[need],
            nb.ahead_speed_mps[need],
            nb.ahead_accel_mps2[need],
            controlled[need],
            np.where(role[need] == Role.JOINING, self.catchup_speed_mps, v_f),
        ).accel_mps2
        no_wall = np.zeros(i.size, bool)
        ol = np.where(of >= 0, nb.leader[i], -1)
        sp_c, av_c, aa_c = ahead_of(i, nl, no_wall)
        sp_n = np.where(nf >= 0, x[i] - x[np.maximum(nf, 0)], FAR_SPACING_M)
        sp_o, av_o, aa_o = ahead_of(of, ol, ramp[i] & (nb.leader[i] < 0))
        fv, ov = v[np.maximum(nf, 0)], v[np.maximum(of, 0)]
        k = i.size
        hyp = self.mobil_planner.accel(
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
        b, sj, dt = self.brake_mps2, m.road.jam_spacing_m, m.step_s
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
        )
        # KTH 2007 eq 1 with the motion model's own step: the new follower's next acceleration.
        has_nf = np.flatnonzero(nf >= 0)
        a_n_step = self.planner.accel(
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
            return False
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
        self.lane_changes += movers.size
        return True

    def _yield_to_mergers(self, nb: Neighbours) -> Neighbours:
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
        - the invariant holds behind it (`gap_is_safe`: bumper gap >= min_gap, full braking
          stays within the guard), so the yield itself is safe;
        - following it over MOBIL's horizon takes no more than b_safe (KTH 2007 eq 1, the same
          limit as for the new follower of a lane change): Hidas's acceptable deceleration;
        - it is not a platoon follower or joiner (those keep to their controller).
        The yielder's acceleration is then the smaller of its planner's acceleration behind the
        real leader and behind the virtual one (Hidas: the minimum of both car-following
        accelerations), given by substituting the virtual leader in its view of what is ahead
        where that binds harder: the real leader's constraint always applies, and a lower speed
        never breaks the guard's invariant behind the real leader. The merge itself is still
        the mandatory change of `_change_lanes`, with all its safety tests.
        """
        c = self.corridor
        s, m, lc = self._v, self.model, self.config.lane_change
        lane = s["lane"]
        prev_f, prev_r = self._yield_pairs
        self._yield_pairs = (np.zeros(0, np.int64), np.zeros(0, np.int64))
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
        controlled = (role == Role.FOLLOWER) | (role == Role.JOINING)
        ramp = lane < 0
        merging = ramp & (x - self._ramp_start[np.maximum(-lane - 1, 0)] >= lc.merge_after_m)

        def virtual_spacing(r: IntArray, f: IntArray) -> FloatArray:
            # The ramp vehicle taken min_gap - (s_j - L) further back, so that a yielder stopped
            # behind it leaves the bumper gap the merge needs (`gap_is_safe`'s min_gap).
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
            ok &= can_brake_fully(v[f], sp, v[r], self.brake_mps2, sj, m.step_s)
            cap = np.minimum(v_f, s["seek_cap_mps"][f])
            a_horizon = self.mobil_planner.accel(
                v[f], sp, v[r], a[r], np.zeros(f.size, bool), cap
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
        self._yield_pairs = (ids[f], ids[r])
        self.yields += int(f.size)
        # Where the virtual leader binds harder, it is what the yielder sees ahead.
        no = np.zeros(f.size, bool)
        cap = np.minimum(v_f, s["seek_cap_mps"][f])
        sp = virtual_spacing(r, f)
        real = self.planner.accel(
            v[f], nb.spacing_m[f], nb.ahead_speed_mps[f], nb.ahead_accel_mps2[f], no, cap
        ).accel_mps2
        virtual = self.planner.accel(v[f], sp, v[r], a[r], no, cap).accel_mps2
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

    # ---- platoons -----------------------------------------------------------------------------
    def form_platoons(self, nb: Neighbours) -> None:
        """`update_formation` on each platooning lane, front first; in per-link mode the vehicle
        ahead on another link does not count, so a platoon never spans a link end."""
        now = self.time_s
        if not self.platoon_lanes:
            return
        s, m = self._v, self.model
        lane, x, v = s["lane"], s["position_m"], s["speed_mps"]
        is_cav = s["vehicle_class"] == VehicleClass.CAV
        link = self.corridor.link_of(x) if self.config.policy.per_link else None
        for ln in self.platoon_lanes:
            lo, hi = (int(b) for b in np.searchsorted(lane, [ln, ln + 1]))
            if hi == lo:
                continue
            idx = np.arange(hi - 1, lo - 1, -1)  # front first
            k = idx.size
            ahead = np.arange(k, dtype=np.int64) - 1
            if link is not None:
                li = link[idx]
                cut = np.concatenate(([False], li[1:] != li[:-1]))
                ahead = np.where(cut, -1, ahead)
            spacing = np.where(ahead >= 0, nb.spacing_m[idx], FAR_SPACING_M)
            ahead_v = np.where(ahead >= 0, nb.ahead_speed_mps[idx], v[idx])
            state = FormationState(
                s["role"][idx],
                s["platoon_id"][idx],
                s["join_since_s"][idx],
                s["retry_at_s"][idx],
                self._next_platoon_id,
            )
            update_formation(
                state,
                now,
                is_cav[idx],
                ahead,
                spacing,
                v[idx],
                ahead_v,
                m,
            )
            s["role"][idx], s["platoon_id"][idx] = state.role, state.platoon_id
            s["join_since_s"][idx], s["retry_at_s"][idx] = state.join_since_s, state.retry_at_s
            self._next_platoon_id = state.next_platoon_id

    # ---- leaving, collisions, records ---------------------------------------------------------
    def _leave(self) -> None:
        """Book and remove the vehicles at their destination; one not in lane 0 at its diverge
        misses the exit and drives on to the corridor end."""
        s, now = self._v, self.time_s
        x, dest, lane = s["position_m"], s["destination"], s["lane"]
        at = x >= self._dest_x[dest]
        if not at.any():
            return
        done = at & ((dest == self._end_dest) | (lane == 0))
        missed = at & ~done
        if missed.any():
            dest[missed] = self._end_dest
            s["missed_exit"][missed] = True
            self.missed_exits += int(np.count_nonzero(missed))
        for i in np.flatnonzero(done).tolist():
            entry = float(s["entry_time_s"][i])
            self._trips.append(
                (
                    int(s["vehicle_id"][i]),
                    int(s["vehicle_class"][i]),
                    int(s["origin"][i]),
                    int(dest[i]),
                    entry,
                    now,
                    now - entry,
                    float(s["delay_s"][i]),
                    float(s["fuel_l"][i]),
                    float(s["fuel_drag_on_l"][i]),
                    entry - float(s["arrival_time_s"][i]),
                    float(x[i] - s["entry_position_m"][i]),
                    bool(s["missed_exit"][i]),
                )
            )
        if done.any():
            self._take(~done)

    def _check_collisions(self) -> None:
        """Bumper contact between consecutive vehicles of a lane (ramp lanes included), and any
        front past the end of an acceleration lane; each contact counts once when it begins."""
        s = self._v
        x, lane, length = s["position_m"], s["lane"], s["length_m"]
        n = x.size
        if n == 0:
            return
        has = np.zeros(n, bool)
        has[:-1] = lane[1:] == lane[:-1]
        gap = np.full(n, np.inf)
        gap[:-1] = x[1:] - length[1:] - x[:-1]
        gap = np.where(has, gap, np.inf)
        if has.any():
            self.min_gap_m = min(self.min_gap_m, float(gap.min()))
        contact = gap <= 0.0
        if self.corridor.on_ramps:
            ramp = lane < 0
            contact |= ramp & (x >= self._ramp_end[np.maximum(-lane - 1, 0)])
        self.collisions += int(np.count_nonzero(contact & ~s["in_contact"]))
        s["in_contact"] = contact

    def _record(
        self, now: float, a: FloatArray, gap: FloatArray, error: FloatArray, rate: FloatArray
    ) -> None:
        s = self._v
        chunk = np.zeros(s["position_m"].size, TRAJECTORY_DTYPE)
        chunk["time_s"] = now
        for name in (
            "vehicle_id",
            "vehicle_class",
            "lane",
            "position_m",
            "speed_mps",
            "platoon_id",
            "role",
        ):
            chunk[name] = s[name]
        chunk["accel_mps2"] = a
        chunk["gap_m"] = gap
        chunk["spacing_error_m"] = error
        chunk["fuel_rate_lps"] = rate
        self._trajectory_chunks.append(chunk)
