"""The embedded engine, one for every road: mixed CAV and human traffic, fixed step, seeded.

A single-lane road is a corridor of one lane without ramps (`config.single_lane`). Vehicles
enter at their origin (the corridor start, one per lane per step, or an on-ramp's acceleration
lane) when there is room, change lanes by the scenario's lane-change model (MOBIL), drive by
the motion planner (the controller for platoon members, the RPA for everyone else), form
platoons lane by lane on the platooning lanes, and leave at their destination, where travel
time, delay (eq 18), fuel (VT-CPFM) and class are booked (`booking`).

One step, all decisions from the state at time t (a Jacobi step, exactly as the distributed
nodes do in lockstep):
1. arrivals queue at their origin; queue heads enter where there is room;
2. lane changes take effect at once; lane-0 vehicles may yield to merging ones (the merging
   model); incidents impose their speeds;
3. formation on the platooning lanes (a platoon breaks at a link end in per-link mode);
4. the planner for everyone, `integrate`, fuel and delay;
5. vehicles past their destination leave; collisions are detected lane by lane.

State is the vehicle table of `platoon.road.traffic` (columns sorted by (lane, position)).
The per-vehicle rules are compiled kernels (`platoon.model.jit`: the planner, what each vehicle
sees ahead, MOBIL, merging, formation, fuel, collisions), a pass over the table each instead of
a hundred numpy calls; Python loops run only over the vehicles that enter or leave.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from platoon.behaviour.controller import spacing_error_m
from platoon.behaviour.guard import platform_accel_mps2
from platoon.behaviour.lanechange import LANE_CHANGE_MODELS, MERGE_MODELS
from platoon.behaviour.lanechange.base import LaneContext
from platoon.behaviour.planner import FleetPlanner, integrate
from platoon.behaviour.stability import stabilised
from platoon.engine.booking import (
    BookingMixin,
    JoinBooks,
    ReportedState,
    Result,
    TripRow,
    apply_reported,
)
from platoon.engine.config import UNLIMITED, Overrides, SimConfig
from platoon.engine.entry import EntryMixin
from platoon.engine.platoons import FormationMixin
from platoon.engine.v2v import V2vMixin
from platoon.model.actuation import virtual_state
from platoon.model.fuel import (
    delay_increment_s,
)
from platoon.model.params import Model
from platoon.road.demand import Arrivals, draw_arrivals
from platoon.road.traffic import Columns, Neighbours, is_sorted, neighbours, sorted_order
from platoon.types import LinkMode, Role, VehicleClass, controlled_mask

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

_JOINING, _SAFE_STOP = int(Role.JOINING), int(LinkMode.SAFE_STOP)  # (enum lookups cost per step)


def planned_cav_ids(config: SimConfig) -> list[int]:
    """Ids of the CAVs the run's demand will bring (ids are 1, 2, ... in arrival order)."""
    arrivals = draw_arrivals(
        config.corridor,
        config.od,
        config.cav_share,
        min(config.duration_s, config.demand_until_s),
        config.seed,
        config.poisson,
    )
    return [i + 1 for i in np.flatnonzero(arrivals.vehicle_class == VehicleClass.CAV).tolist()]


class Simulation(EntryMixin, BookingMixin, V2vMixin, FormationMixin):
    """A run on a corridor; `step()` advances one fixed step, `run()` to the end."""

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
        "fuel_rate_lps",  #: the fuel rate over the last step (eq 17), for /world/state
        "join_since_s",
        "retry_at_s",
        "last_change_s",
        "seek_cap_mps",
        "actuator_mps2",  #: the acceleration the drivetrain realised over the last step
    )
    _INTS = (
        "vehicle_id",
        "vehicle_class",
        "lane",
        "origin",
        "destination",
        "role",
        "last_role",  #: the role the last step ended with (for the join books)
        "platoon_id",
        "group",  #: the vehicle's type: index into the planners (heterogeneous fleets)
        "link_mode",  #: a CAV's `LinkMode` (cooperative, radar-only, ...)
        "fresh_since",  #: step from which a degraded CAV's V2V data have been fresh, else -1
        "burst_bits",  #: a CAV's Gilbert-Elliott history: bit d = bad state d steps ago
        "link_sender",  #: the connected vehicle ahead a CAV listens to (0: none)
        "link_since",  #: the step from which it has
    )
    _BOOLS = (
        "missed_exit",
        "in_contact",
        "link_head",  #: heads a platoon cut at a link end (`formation`): keeps the controller
    )

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        policy = config.policy
        max_size = UNLIMITED if policy.max_size is None else policy.max_size
        model = replace(
            config.model, platooning=replace(config.model.platooning, max_size=max_size)
        )
        self.model, why = stabilised(model)
        #: why a vehicle type's parameters differ from the scenario's (string stability)
        self.notes: list[str] = [] if why is None else [f"every vehicle: {why}"]
        self.corridor = config.corridor
        self.fleet = config.fleet
        self.planner = FleetPlanner([self.model], compiled=True)
        #: the same motion model over MOBIL's horizon, for the lane-change accelerations
        self._horizon_model = replace(self.model, step_s=config.lane_change.horizon_s)
        self.horizon_planner = FleetPlanner([self._horizon_model], compiled=True)
        self._groups: dict[Overrides, int] = {Overrides(): 0}
        self.brake_mps2 = -self.planner.min_accel_mps2
        self.platoon_lanes = policy.platooning_lanes(self.corridor.lanes)
        self.lane_change_model = LANE_CHANGE_MODELS[config.lane_change.model]()
        self.merge_model = MERGE_MODELS[config.lane_change.merging]()
        self.step_index = 0
        self.collisions = 0
        self.min_gap_m = np.inf
        self.lane_changes = 0
        self.joins = JoinBooks()
        self.missed_exits = 0
        self._vehicle_updates = 0
        self._next_platoon_id = 1
        self._platoon_sizes: NDArray[np.int64] | None = None
        self._ramp_start = self.corridor.ramp_start_m
        self._ramp_end = self.corridor.ramp_end_m
        self._dest_x = self.corridor.destination_position_m
        self._end_dest = len(self.corridor.off_ramps)
        self._v: Columns = {
            **{k: np.zeros(0) for k in self._FLOATS},
            **{k: np.zeros(0, np.int64) for k in self._INTS},
            **{k: np.zeros(0, bool) for k in self._BOOLS},
            #: commands not yet acting (pure delay), vehicles x the longest delay, oldest first
            "pending_mps2": np.zeros((0, self.planner.max_delay_steps)),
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
        self._incident_vehicle: dict[int, int] = {}
        self._trips: list[TripRow] = []
        self._trajectory_chunks: list[NDArray[np.void]] = []
        self._fuel_table = np.zeros((0, 0))
        self._init_v2v()

    # ---- state access -------------------------------------------------------------------------
    @property
    def vehicles(self) -> dict[str, np.ndarray]:
        """Arrays of the vehicles on the road, sorted by (lane, position) (copies)."""
        return {k: a.copy() for k, a in self._v.items()}

    @property
    def catchup_speed_mps(self) -> float:
        """The speed a joiner may drive at."""
        return self.model.platooning.catchup_speed_factor * self.model.road.free_speed_mps

    def lane_context(self) -> LaneContext:
        """What the lane-change and merging models see besides the table."""
        return LaneContext(
            self.corridor,
            self.model,
            self.config.lane_change,
            self.planner,
            self.horizon_planner,
            self.platoon_lanes,
            self.catchup_speed_mps,
        )

    def group_of(self, vehicle_id: int, vehicle_class: int) -> int:
        """The vehicle type (planner group) of one vehicle, added on first use."""
        overrides = self.fleet.overrides_of(vehicle_id, vehicle_class)
        group = self._groups.get(overrides)
        if group is None:
            model, why = self.fleet.model_of(self.model, vehicle_id, vehicle_class)
            group = self.planner.add(model)
            self.horizon_planner.add(replace(model, step_s=self._horizon_model.step_s))
            self._groups[overrides] = group
            if why is not None:
                self.notes.append(f"vehicle type {overrides}: {why}")
            width = self.planner.max_delay_steps - self._v["pending_mps2"].shape[1]
            if width > 0:  # a longer delay than any so far: a wider pipeline
                self._v["pending_mps2"] = np.pad(self._v["pending_mps2"], ((0, 0), (0, width)))
        return group

    def set_overrides(self, vehicle_id: int, overrides: Overrides) -> None:
        """One vehicle's own parameters (a CAV node announced them), from now on."""
        if overrides == Overrides():
            return
        self.fleet = self.fleet.with_vehicle(vehicle_id, overrides)
        hit = np.flatnonzero(self._v["vehicle_id"] == vehicle_id)
        if hit.size:
            i = int(hit[0])
            self._v["group"][i] = self.group_of(vehicle_id, int(self._v["vehicle_class"][i]))

    def model_of(self, vehicle_id: int, vehicle_class: int) -> Model:
        """The `Model` one vehicle drives with (its type's)."""
        return self.planner.planners[self.group_of(vehicle_id, vehicle_class)].model

    def add_vehicles(
        self,
        position_m: ArrayLike,
        speed_mps: ArrayLike,
        vehicle_class: ArrayLike,
        lane: ArrayLike = 0,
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
        cls = np.broadcast_to(np.asarray(vehicle_class, np.int64), (n,))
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
                "vehicle_class": cls,
                "lane": np.broadcast_to(np.asarray(lane, np.int64), (n,)),
                "destination": np.broadcast_to(np.asarray(dest, np.int64), (n,)),
                "group": self._groups_of(ids, cls),
            }
        )
        self._sort()
        return ids

    def add_vehicle(self, position_m: float, speed_mps: float, vehicle_class: int) -> int:
        """Place one vehicle in lane 0 (initial conditions, tests); returns its id."""
        return int(self.add_vehicles([position_m], [speed_mps], [vehicle_class])[0])

    def _groups_of(self, ids: IntArray, classes: IntArray) -> IntArray:
        if not self.fleet.by_class and not self.fleet.by_vehicle:
            return np.zeros(ids.size, np.int64)
        return np.array(
            [self.group_of(v, c) for v, c in zip(ids.tolist(), classes.tolist(), strict=True)],
            np.int64,
        )

    # ---- one step -----------------------------------------------------------------------------
    def step(self) -> None:
        """Advance every vehicle by one step from the state at time t (the embedded engine)."""
        nb = self.begin_step()
        self.form_platoons(nb)
        self.finish_step(nb, self.plan(nb))

    def begin_step(self) -> Neighbours:
        """Let arrivals in, change lanes, apply incidents: what each vehicle sees then is the
        state at t that the rest of the step's decisions use."""
        now = self.time_s
        self._arrive(now)
        self._insert(now)
        nb = self._view()
        if self.corridor.lanes > 1 or self.corridor.on_ramps:
            ctx = self.lane_context()
            changed = self.lane_change_model.change_lanes(self._v, nb, ctx, now, self.step_index)
            if changed:
                self.lane_changes += changed
                self._sort()
                nb = self._view()
            if self.corridor.on_ramps:
                nb = self.merge_model.yield_to_mergers(self._v, nb, ctx)
        nb.hold_speed_mps = self._incident_holds(now)
        return nb

    def _view(self) -> Neighbours:
        """What each vehicle sees ahead, with the virtual vehicles of lagged drivetrains."""
        nb = neighbours(self._v, self._ramp_end)
        if not self.planner.ideal:
            s, w, adv = self._v, np.empty(nb.leader.size), np.empty(nb.leader.size)
            for g, planner in enumerate(self.planner.planners):
                idx = np.flatnonzero(s["group"] == g)
                w[idx], adv[idx] = virtual_state(
                    s["speed_mps"][idx],
                    s["actuator_mps2"][idx],
                    s["pending_mps2"][idx, : planner.delay_steps],
                    planner.lag_time_constant_s,
                    self.brake_mps2,
                    self.model.step_s,
                )
            nb.virtual_speed_mps, nb.virtual_advance_m = w, adv
        return nb

    def plan(self, nb: Neighbours) -> FloatArray:
        """Every vehicle's constrained acceleration: humans and leaders by RPA, members,
        joiners and the heads of platoons cut at a link end by the controller (joiners capped
        at the catch-up speed), CAVs on what they perceive (V2V or radar) and degraded ones by
        the radar-only law."""
        s, m = self._v, self.model
        role, group = s["role"], s["group"]
        cap = np.where(role == _JOINING, self.catchup_speed_mps, m.road.free_speed_mps)
        cap = np.minimum(cap, s["seek_cap_mps"])
        spacing, ahead_v, ahead_a = nb.spacing_m, nb.ahead_speed_mps, nb.ahead_accel_mps2
        controlled, hold = controlled_mask(role, s["link_head"]), nb.hold_speed_mps
        seen = self.perceive_cavs(nb)
        if seen is not None:
            rows, p = seen
            spacing, ahead_v, ahead_a = spacing.copy(), ahead_v.copy(), ahead_a.copy()
            spacing[rows], ahead_v[rows] = p.spacing_m, p.ahead_speed_mps
            ahead_a[rows] = p.ahead_accel_mps2
            radar = rows[p.radar_control]
            if radar.size:
                group, controlled = group.copy(), controlled.copy()
                group[radar] = [self.radar_group(g) for g in group[radar].tolist()]
                controlled[radar] = True
        stopping = np.flatnonzero(s["link_mode"] >= _SAFE_STOP)
        if stopping.size:  # a safe stop, or the platform's watchdog: brake to a stop
            hold = np.full(role.size, np.inf) if hold is None else hold.copy()
            hold[stopping] = 0.0
        return self.planner.accel(
            group,
            s["speed_mps"],
            spacing,
            ahead_v,
            ahead_a,
            controlled,
            cap,
            hold,
            None if self.planner.ideal else s["actuator_mps2"],
            None if self.planner.ideal else s["pending_mps2"],
        ).accel_mps2

    def finish_step(
        self,
        nb: Neighbours,
        accel_mps2: FloatArray,
        reported: Mapping[int, ReportedState] | None = None,
        plant: bool = False,
    ) -> None:
        """Move every vehicle with `accel_mps2`, book fuel and delay, let vehicles leave, detect
        collisions.

        Vehicles in `reported` (the CAVs of a distributed run, by id) take the state, role and
        platoon they report for the end of the step instead. With `plant` (real time) the
        world is their vehicle instead: each reported acceleration is a command that the
        platform applies through `guard.platform_accel_mps2` on the true state, so no
        controller, late or lied to, can move a vehicle into a collision or off its physics.
        """
        m, s = self.model, self._v
        now, dt = self.time_s, m.step_s
        x, v = s["position_m"], s["speed_mps"]
        if not self.planner.ideal:  # the drivetrain between command and acceleration
            accel_mps2 = self.planner.actuate(
                s["group"], accel_mps2, s["actuator_mps2"], s["pending_mps2"]
            )
            s["actuator_mps2"] = accel_mps2
        if reported and plant:  # a CAV's beacon carries its realised acceleration
            rows = np.flatnonzero(np.isin(s["vehicle_id"], list(reported)))
            command = [reported[vid].accel_mps2 for vid in s["vehicle_id"][rows].tolist()]
            accel_mps2 = accel_mps2.copy()
            accel_mps2[rows] = platform_accel_mps2(
                command,
                v[rows],
                nb.spacing_m[rows],
                nb.ahead_speed_mps[rows],
                self.brake_mps2,
                m.road.jam_spacing_m,
                dt,
            )
        x_new, v_new, a_eff = integrate(x, v, accel_mps2, dt, compiled=True)
        if reported:
            before = s["link_mode"].copy()
            apply_reported(
                reported,
                s["vehicle_id"],
                x_new,
                v_new,
                a_eff,
                s["role"],
                s["platoon_id"],
                s["link_mode"],
                motion=not plant,
            )
            self._book_link_changes(s["vehicle_id"], before, s["link_mode"])
            if not self.planner.ideal:  # a CAV's drivetrain state, as far as its beacon says
                mine = np.isin(s["vehicle_id"], list(reported))
                s["actuator_mps2"][mine] = a_eff[mine]
                s["pending_mps2"][mine] = a_eff[mine, None]
        role, cav = s["role"], s["vehicle_class"] == VehicleClass.CAV
        self.joins = self.joins.booked(s["last_role"], role, cav, dt)
        s["last_role"] = role.copy()
        rate, rate_drag = self._fuel_rates(nb, v, a_eff)
        s["fuel_rate_lps"] = rate
        s["fuel_l"] = s["fuel_l"] + rate * dt
        if self._books_drag_fuel:
            s["fuel_drag_on_l"] = s["fuel_drag_on_l"] + rate_drag * dt
        s["delay_s"] = s["delay_s"] + delay_increment_s(v, m.road.free_speed_mps, dt)
        if self.config.record_trajectories:
            error = np.where(  # eq 11 of the members and joiners (a head is a leader)
                controlled_mask(s["role"]),
                spacing_error_m(
                    nb.spacing_m, v, m.road.jam_spacing_m, self.planner.time_gap_s(s["group"])
                ),
                np.nan,
            )
            self._record(now, a_eff, nb.gap_m, error, rate)
        s["position_m"], s["speed_mps"], s["accel_mps2"] = x_new, v_new, a_eff
        self._record_beacons(x_new, v_new, a_eff)
        self._vehicle_updates += x.size
        self.step_index += 1
        self._leave()
        self._sort()
        self._check_collisions()

    def run(self) -> Result:
        """Run to `duration_s`, or until the demand is over and everyone has left; return the
        trips and measures."""
        steps = self.config.steps
        while self.step_index < steps and not self.finished:
            self.step()
        return self.result()

    @property
    def done(self) -> bool:
        """The run is over: `duration_s` reached, or everyone has left."""
        return self.step_index >= self.config.steps or self.finished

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

    @property
    def finished(self) -> bool:
        """No more arrivals, nobody queued and nobody on the road: later steps change nothing."""
        return (
            self._arrival_index == self.arrivals.time_s.size
            and self._v["position_m"].size == 0
            and not any(self._queues)
        )

    # ---- incidents ----------------------------------------------------------------------------
    def _incident_holds(self, now: float) -> FloatArray | None:
        """Imposed speeds of the vehicles an incident holds (inf elsewhere), None if none."""
        if not self.config.incidents:
            return None
        s = self._v
        x, lane, ids = s["position_m"], s["lane"], s["vehicle_id"]
        hold = np.full(x.size, np.inf)
        for k, incident in enumerate(self.config.incidents):
            if not incident.start_s <= now < incident.start_s + incident.duration_s:
                continue
            if k not in self._incident_vehicle:  # pick the vehicle once, when it starts
                past = np.flatnonzero((lane == incident.lane) & (x >= incident.position_m))
                self._incident_vehicle[k] = int(ids[past[0]]) if past.size else -1
            hold[ids == self._incident_vehicle[k]] = incident.speed_mps
        return hold

    # ---- state bookkeeping --------------------------------------------------------------------
    def _append(self, new: dict[str, np.ndarray]) -> None:
        """Append vehicles (fields not given start at zero / NONE / False)."""
        n = next(iter(new.values())).size
        for k, arr in self._v.items():
            add = new.get(k)
            zeros = np.zeros((n, *arr.shape[1:]), arr.dtype)
            self._v[k] = np.concatenate((arr, zeros if add is None else add))

    def _take(self, keep: NDArray[np.int64] | BoolArray) -> None:
        for k in self._v:
            self._v[k] = self._v[k][keep]

    def _sort(self) -> None:
        """Order by (lane, position): a vehicle's leader is then the next entry of its lane.
        Most steps nobody entered, changed lanes or overtook, and the check is all they cost."""
        lane, x = self._v["lane"], self._v["position_m"]
        if lane.size < 2 or is_sorted(lane, x):
            return
        self._take(sorted_order(lane, x))
