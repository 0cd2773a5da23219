"""The embedded engine: one lane of road with mixed CAV and human traffic, fixed step, seeded.

Vehicles arrive at the road's start by the demand (a vertical entry queue), drive by
`MotionPlanner` (RPA for humans and platoon leaders, the time-gap controller for followers and
joiners), form platoons by `update_formation`, and leave at the road's end, where their travel
time, delay (eq 18) and fuel (VT-CPFM) are booked. Every vehicle moves from the state of time t
(a Jacobi step), exactly as the distributed nodes do in lockstep.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from platoon.control import FAR_SPACING_M, MotionPlanner, Plan, integrate, spacing_error_m
from platoon.formation import FormationState, update_formation
from platoon.fuel import delay_increment_s, engine_power_kw, fuel_rate_lps, platoon_drag_ratio
from platoon.params import Model
from platoon.types import Role, VehicleClass

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Demand:
    """Arrivals at the road's start."""

    flow_vph: float = 1800.0  #: mean arrival rate, veh/h
    cav_share: float = 0.5  #: market penetration rate of CAVs, 0..1
    poisson: bool = True  #: exponential headways (else uniform)
    until_s: float = float("inf")  #: no arrivals after this time


@dataclass(frozen=True)
class Incident:
    """A slowdown: at `start_s` the vehicle nearest downstream of `position_m` (the last one at or
    past it) must brake to `speed_mps`, as hard as it takes, and hold it for `duration_s`."""

    start_s: float
    duration_s: float
    speed_mps: float
    position_m: float = 0.0


@dataclass(frozen=True)
class SimConfig:
    """A complete single-lane run."""

    model: Model = field(default_factory=Model)
    road_length_m: float = 3000.0
    duration_s: float = 600.0
    demand: Demand = field(default_factory=Demand)
    incidents: tuple[Incident, ...] = ()
    seed: int = 1
    record_trajectories: bool = False


@dataclass(frozen=True)
class StepView:
    """The state at time t of every vehicle on the road, front first, and what each sees ahead."""

    step: int
    time_s: float
    vehicle_id: IntArray
    vehicle_class: IntArray
    position_m: FloatArray
    speed_mps: FloatArray
    accel_mps2: FloatArray  #: over the previous step
    length_m: FloatArray
    ahead: IntArray  #: index of the vehicle ahead, -1 for none
    spacing_m: FloatArray  #: front to front; FAR_SPACING_M for the first
    ahead_speed_mps: FloatArray  #: own speed for the first
    ahead_accel_mps2: FloatArray  #: 0 for the first
    gap_m: FloatArray  #: bumper to bumper; inf for the first
    hold_speed_mps: (
        FloatArray | None
    )  #: imposed by an incident (inf where none); None: no incident


@dataclass(frozen=True)
class ReportedState:
    """A CAV's own account of its state at the end of a step (its V2V beacon)."""

    position_m: float
    speed_mps: float
    accel_mps2: float
    role: int
    platoon_id: int


def apply_reported(
    reported: Mapping[int, ReportedState],
    vehicle_id: IntArray,
    position_m: FloatArray,
    speed_mps: FloatArray,
    accel_mps2: FloatArray,
    role: IntArray,
    platoon_id: IntArray,
) -> None:
    """Give the vehicles in `reported` (the CAVs of a distributed run, by id) the end-of-step
    state, role and platoon they report, in place."""
    for i, vid in enumerate(vehicle_id.tolist()):
        state = reported.get(vid)
        if state is not None:
            position_m[i], speed_mps[i], accel_mps2[i] = (
                state.position_m,
                state.speed_mps,
                state.accel_mps2,
            )
            role[i], platoon_id[i] = state.role, state.platoon_id


TRIP_DTYPE = np.dtype(
    [
        ("vehicle_id", np.int64),
        ("vehicle_class", np.int64),
        ("entry_time_s", np.float64),
        ("exit_time_s", np.float64),
        ("travel_time_s", np.float64),
        ("delay_s", np.float64),
        ("fuel_l", np.float64),
        ("entry_wait_s", np.float64),
    ]
)

TRAJECTORY_DTYPE = np.dtype(
    [
        ("time_s", np.float64),
        ("vehicle_id", np.int64),
        ("vehicle_class", np.int64),
        ("position_m", np.float64),
        ("speed_mps", np.float64),
        ("accel_mps2", np.float64),
        ("gap_m", np.float64),
        ("spacing_error_m", np.float64),
        ("fuel_rate_lps", np.float64),
        ("platoon_id", np.int64),
        ("role", np.int64),
    ]
)


@dataclass
class Result:
    """What a run produced."""

    trips: NDArray[np.void]  #: one TRIP_DTYPE row per vehicle that left the road
    trajectories: NDArray[np.void]  #: TRAJECTORY_DTYPE rows, one per vehicle and step, if recorded
    collisions: int
    steps: int
    vehicle_updates: int  #: sum over steps of the vehicles on the road
    on_road_at_end: int
    queued_at_end: int
    min_gap_m: float  #: smallest bumper gap seen between consecutive vehicles


def planned_arrivals(config: SimConfig) -> tuple[FloatArray, IntArray]:
    """Arrival times and classes of the run's whole demand, drawn from its seed.

    Vehicles get ids 1, 2, ... in this order (they enter in arrival order), so a launcher knows
    up front which ids are CAVs and can start their nodes.
    """
    demand = config.demand
    rng = np.random.default_rng(config.seed)
    rate_vps = demand.flow_vph / 3600.0
    end_s = min(config.duration_s, demand.until_s)
    times: list[float] = []
    classes: list[int] = []
    t = 0.0
    while rate_vps > 0.0:
        t += float(rng.exponential(1.0 / rate_vps)) if demand.poisson else 1.0 / rate_vps
        if t >= end_s:
            break
        times.append(t)
        classes.append(int(rng.random() < demand.cav_share))
    return np.array(times), np.array(classes, dtype=np.int64)


def planned_cav_ids(config: SimConfig) -> list[int]:
    """Ids of the CAVs the run's demand will bring (see `planned_arrivals`)."""
    _, classes = planned_arrivals(config)
    return [i + 1 for i in np.flatnonzero(classes == VehicleClass.CAV).tolist()]


class Simulation:
    """A single-lane run; `step()` advances one fixed step, `run()` to the end."""

    _FLOAT_FIELDS = (
        "position_m",
        "speed_mps",
        "accel_mps2",
        "entry_time_s",
        "arrival_time_s",
        "delay_s",
        "fuel_l",
        "length_m",
    )
    _INT_FIELDS = ("vehicle_id", "vehicle_class")

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.model = config.model
        self.planner = MotionPlanner(config.model)
        self.rng = np.random.default_rng(config.seed)
        self.step_index = 0
        self.collisions = 0
        self.min_gap_m = np.inf
        self._vehicle_updates = 0
        self._next_id = 1
        self._formation = FormationState(*(np.zeros(0, np.int64),) * 2, *(np.zeros(0),) * 2)
        self._lane: dict[str, np.ndarray] = {
            **{name: np.zeros(0) for name in self._FLOAT_FIELDS},
            **{name: np.zeros(0, np.int64) for name in self._INT_FIELDS},
        }
        self._in_contact = np.zeros(0, bool)
        self._incident_vehicle: dict[int, int] = {}
        self._queue: list[tuple[float, int]] = []  # (arrival time, class), oldest first
        self._arrivals = planned_arrivals(config)
        self._arrival_index = 0
        self._trips: list[tuple[int, int, float, float, float, float, float, float]] = []
        self._trajectory_chunks: list[NDArray[np.void]] = []
        self.last_spacing_error_m = np.zeros(0)
        self.last_fuel_rate_lps = np.zeros(0)
        self.last_step_ids = np.zeros(0, np.int64)
        self.last_gap_m = np.zeros(0)

    # ---- state access -------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Sim time at the start of the next step."""
        return self.step_index * self.model.step_s

    @property
    def vehicles(self) -> dict[str, np.ndarray]:
        """Arrays of the vehicles on the road, front first (role/platoon from the formation)."""
        lane = dict(self._lane)
        lane["role"] = self._formation.role
        lane["platoon_id"] = self._formation.platoon_id
        return lane

    def add_vehicle(self, position_m: float, speed_mps: float, vehicle_class: VehicleClass) -> int:
        """Place one vehicle behind the last one (initial conditions, tests); returns its id."""
        return int(self.add_vehicles([position_m], [speed_mps], [vehicle_class])[0])

    def add_vehicles(
        self,
        position_m: ArrayLike,
        speed_mps: ArrayLike,
        vehicle_class: ArrayLike,
    ) -> IntArray:
        """Place vehicles, front first, behind the last one on the road; returns their ids."""
        x = np.asarray(position_m, dtype=np.float64)
        tail = (
            self._lane["position_m"][-1:] if self._lane["position_m"].size else np.array([np.inf])
        )
        if np.any(np.diff(np.concatenate((tail, x))) >= 0.0):
            raise ValueError("vehicles must be added front to back")
        n = x.size
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        new: dict[str, np.ndarray] = {
            "position_m": x,
            "speed_mps": np.broadcast_to(np.asarray(speed_mps, dtype=np.float64), (n,)),
            "length_m": np.full(n, self.model.vehicle.length_m),
            "entry_time_s": np.full(n, self.time_s),
            "arrival_time_s": np.full(n, self.time_s),
            "vehicle_id": ids,
            "vehicle_class": np.broadcast_to(np.asarray(vehicle_class, dtype=np.int64), (n,)),
        }
        for name in self._lane:
            add = new.get(name)
            if add is None:
                add = np.zeros(n, self._lane[name].dtype)
            self._lane[name] = np.concatenate((self._lane[name], add))
        f = self._formation
        f.role = np.concatenate((f.role, np.zeros(n, np.int64)))
        f.platoon_id = np.concatenate((f.platoon_id, np.zeros(n, np.int64)))
        f.join_since_s = np.concatenate((f.join_since_s, np.zeros(n)))
        f.retry_at_s = np.concatenate((f.retry_at_s, np.zeros(n)))
        self._in_contact = np.concatenate((self._in_contact, np.zeros(n, bool)))
        return ids

    # ---- one step -----------------------------------------------------------------------------
    def step(self) -> None:
        """Advance every vehicle by one step from the state at time t (the embedded engine)."""
        view = self.begin_step()
        self.form_platoons(view)
        plan = self.plan(view, np.ones(view.position_m.size, bool))
        self.finish_step(view, plan.accel_mps2)

    def begin_step(self) -> StepView:
        """Let arrivals in and return the state at time t that all of this step's decisions use."""
        now = self.time_s
        self._arrive(now)
        self._insert(now)
        lane = self._lane
        x, v, a = lane["position_m"], lane["speed_mps"], lane["accel_mps2"]
        n = x.size
        if n:
            spacing = np.concatenate(([FAR_SPACING_M], x[:-1] - x[1:]))
            ahead_v = np.concatenate((v[:1], v[:-1]))
            ahead_a = np.concatenate(([0.0], a[:-1]))
            gap = np.concatenate(([np.inf], x[:-1] - lane["length_m"][:-1] - x[1:]))
        else:
            spacing = ahead_v = ahead_a = gap = np.zeros(0)
        return StepView(
            step=self.step_index,
            time_s=now,
            vehicle_id=lane["vehicle_id"].copy(),
            vehicle_class=lane["vehicle_class"].copy(),
            position_m=x,
            speed_mps=v,
            accel_mps2=a,
            length_m=lane["length_m"],
            ahead=np.arange(n, dtype=np.int64) - 1,
            spacing_m=spacing,
            ahead_speed_mps=ahead_v,
            ahead_accel_mps2=ahead_a,
            gap_m=gap,
            hold_speed_mps=self._incident_holds(now, x),
        )

    def form_platoons(self, view: StepView) -> None:
        """The formation rules on the state at t (the coordinator's job when distributed)."""
        m = self.model
        is_cav = view.vehicle_class == VehicleClass.CAV
        update_formation(
            self._formation,
            view.time_s,
            is_cav,
            view.ahead,
            view.spacing_m,
            view.speed_mps,
            view.ahead_speed_mps,
            m,
        )

    @property
    def catchup_speed_mps(self) -> float:
        """The speed a joiner may drive at."""
        return self.model.platooning.catchup_speed_factor * self.model.road.free_speed_mps

    def plan(self, view: StepView, which: NDArray[np.bool_]) -> Plan:
        """Every vehicle's constrained acceleration for this step (`which`: a mask of those to
        plan; the others get nan). Humans and leaders drive by RPA, members by the controller."""
        m, f = self.model, self._formation
        is_cav = view.vehicle_class == VehicleClass.CAV
        controlled = is_cav & ((f.role == Role.FOLLOWER) | (f.role == Role.JOINING))
        cap = np.where(f.role == Role.JOINING, self.catchup_speed_mps, m.road.free_speed_mps)
        plan = self.planner.accel(
            view.speed_mps,
            view.spacing_m,
            view.ahead_speed_mps,
            view.ahead_accel_mps2,
            controlled,
            cap,
            view.hold_speed_mps,
        )
        if which.all():
            return plan
        return Plan(np.where(which, plan.accel_mps2, np.nan), plan.spacing_error_m)

    def finish_step(
        self,
        view: StepView,
        accel_mps2: FloatArray,
        reported: Mapping[int, ReportedState] | None = None,
    ) -> None:
        """Move every vehicle, book fuel and delay, detect collisions, let vehicles leave.

        Vehicles in `reported` (the CAVs of a distributed run, by id) take the state they report
        for the end of the step; the others are integrated here with `accel_mps2`.
        """
        m, lane, f = self.model, self._lane, self._formation
        dt, now = m.step_s, view.time_s
        x, v = view.position_m, view.speed_mps
        n = x.size
        x_new, v_new, a_eff = integrate(x, v, accel_mps2, dt)
        if reported:
            apply_reported(reported, view.vehicle_id, x_new, v_new, a_eff, f.role, f.platoon_id)

        # Measures over the step, from the state at t and the acceleration applied.
        drag = np.ones(n)
        if m.fuel.drag_reduction and n:
            pid = f.platoon_id
            same_front = np.concatenate(([False], pid[1:] == pid[:-1])) & (pid > 0)
            same_rear = np.concatenate((same_front[1:], [False]))
            rear_gap = np.concatenate((view.gap_m[1:], [np.inf]))
            drag = platoon_drag_ratio(
                view.gap_m, same_front, rear_gap, same_rear, m.vehicle.length_m
            )
        rate = fuel_rate_lps(engine_power_kw(v, a_eff, m.vehicle, m.road, drag), m.fuel)
        controlled = (f.role == Role.FOLLOWER) | (f.role == Role.JOINING)
        error = np.where(
            controlled,
            spacing_error_m(view.spacing_m, v, m.road.jam_spacing_m, m.controller.time_gap_s),
            np.nan,
        )
        lane["fuel_l"] = lane["fuel_l"] + rate * dt
        lane["delay_s"] = lane["delay_s"] + delay_increment_s(v, m.road.free_speed_mps, dt)
        self.last_spacing_error_m = error
        self.last_fuel_rate_lps = rate
        self.last_step_ids = view.vehicle_id
        lane["position_m"], lane["speed_mps"], lane["accel_mps2"] = x_new, v_new, a_eff
        self._vehicle_updates += n
        self.step_index += 1
        self._check_collisions()
        if self.config.record_trajectories:
            self._record(now, x, v, a_eff, view.gap_m, error, rate)
        self._leave()

    def take_over(self, vehicle_id: int) -> bool:
        """Make a CAV a non-connected vehicle from now on (its node stopped answering)."""
        hit = np.flatnonzero(self._lane["vehicle_id"] == vehicle_id)
        if not hit.size or self._lane["vehicle_class"][hit[0]] != VehicleClass.CAV:
            return False
        i = int(hit[0])
        self._lane["vehicle_class"][i] = VehicleClass.HUMAN
        self._formation.role[i], self._formation.platoon_id[i] = Role.NONE, 0
        return True

    def run(self) -> Result:
        """Run to `duration_s` and return the trips and measures."""
        steps = round(self.config.duration_s / self.model.step_s)
        while self.step_index < steps:
            self.step()
        return self.result()

    def result(self) -> Result:
        """What has been produced so far."""
        trips = np.array(self._trips, dtype=TRIP_DTYPE)
        traj = (
            np.concatenate(self._trajectory_chunks)
            if self._trajectory_chunks
            else np.zeros(0, TRAJECTORY_DTYPE)
        )
        return Result(
            trips=trips,
            trajectories=traj,
            collisions=self.collisions,
            steps=self.step_index,
            vehicle_updates=self._vehicle_updates,
            on_road_at_end=int(self._lane["position_m"].size),
            queued_at_end=len(self._queue),
            min_gap_m=float(self.min_gap_m),
        )

    # ---- helpers ------------------------------------------------------------------------------
    def _incident_holds(self, now: float, x: FloatArray) -> FloatArray | None:
        """Imposed speeds of the vehicles an incident holds (inf elsewhere), None if none."""
        if not self.config.incidents:
            return None
        hold = np.full(x.size, np.inf)
        ids = self._lane["vehicle_id"]
        for k, incident in enumerate(self.config.incidents):
            if not incident.start_s <= now < incident.start_s + incident.duration_s:
                continue
            if k not in self._incident_vehicle:  # pick the vehicle once, when it starts
                past = np.flatnonzero(x >= incident.position_m)
                self._incident_vehicle[k] = int(ids[past[-1]]) if past.size else -1
            hold[ids == self._incident_vehicle[k]] = incident.speed_mps
        return hold

    def _arrive(self, now: float) -> None:
        """Queue the vehicles that arrive during this step."""
        end = now + self.model.step_s
        times, classes = self._arrivals
        while self._arrival_index < times.size and times[self._arrival_index] < end:
            k = self._arrival_index
            self._queue.append((float(times[k]), int(classes[k])))
            self._arrival_index += 1

    def entry_speed_mps(self) -> float | None:
        """The speed the head of the queue would enter at this step, None if it cannot yet.

        The highest speed that meets the RPA steady state and the no-collision guard's invariant
        (it could stop behind the last vehicle braking as hard).
        """
        if not self._queue:
            return None
        m = self.model
        x = self._lane["position_m"]
        if not x.size:
            return m.road.free_speed_mps
        spacing = float(x[-1])
        ahead_v = float(self._lane["speed_mps"][-1])
        room = spacing - m.road.jam_spacing_m
        if room < m.vehicle.length_m:
            return None
        b = -self.planner.min_accel_mps2
        return min(
            m.road.free_speed_mps,
            float(self.planner.road_van_aerde.speed_mps(spacing)),
            float(np.sqrt(ahead_v**2 + 2.0 * b * room) * 0.999),
        )

    def pending_entry(self) -> tuple[int, VehicleClass] | None:
        """Id and class of the vehicle that enters at the coming step (after its arrivals)."""
        self._arrive(self.time_s)
        if self.entry_speed_mps() is None:
            return None
        return self._next_id, VehicleClass(self._queue[0][1])

    def _insert(self, now: float) -> None:
        """Let the head of the queue onto the road at the start when there is room."""
        speed = self.entry_speed_mps()
        if speed is None:
            return
        arrival_s, cls = self._queue.pop(0)
        self.add_vehicle(0.0, speed, VehicleClass(cls))
        self._lane["arrival_time_s"][-1] = arrival_s
        self._lane["entry_time_s"][-1] = now

    def _check_collisions(self) -> None:
        x, length = self._lane["position_m"], self._lane["length_m"]
        if x.size < 2:
            return
        gap = x[:-1] - length[:-1] - x[1:]
        self.min_gap_m = min(self.min_gap_m, float(gap.min()))
        contact = np.concatenate(([False], gap <= 0.0))
        self.collisions += int(np.count_nonzero(contact & ~self._in_contact))
        self._in_contact = contact
        self.last_gap_m = np.concatenate(([np.inf], gap))

    def _record(
        self,
        now: float,
        x: FloatArray,
        v: FloatArray,
        a: FloatArray,
        gap: FloatArray,
        error: FloatArray,
        rate: FloatArray,
    ) -> None:
        lane, f = self._lane, self._formation
        chunk = np.zeros(x.size, TRAJECTORY_DTYPE)
        chunk["time_s"] = now
        chunk["vehicle_id"] = lane["vehicle_id"]
        chunk["vehicle_class"] = lane["vehicle_class"]
        chunk["position_m"], chunk["speed_mps"], chunk["accel_mps2"] = x, v, a
        chunk["gap_m"] = gap
        chunk["spacing_error_m"] = error
        chunk["fuel_rate_lps"] = rate
        chunk["platoon_id"], chunk["role"] = f.platoon_id, f.role
        self._trajectory_chunks.append(chunk)

    def _leave(self) -> None:
        """Book and remove the vehicles whose front passed the road's end (front of the lane)."""
        x = self._lane["position_m"]
        k = int(np.count_nonzero(x >= self.config.road_length_m))
        if k == 0:
            return
        lane, now = self._lane, self.time_s
        for i in range(k):
            self._trips.append(
                (
                    int(lane["vehicle_id"][i]),
                    int(lane["vehicle_class"][i]),
                    float(lane["entry_time_s"][i]),
                    now,
                    now - float(lane["entry_time_s"][i]),
                    float(lane["delay_s"][i]),
                    float(lane["fuel_l"][i]),
                    float(lane["entry_time_s"][i] - lane["arrival_time_s"][i]),
                )
            )
        for name in lane:
            lane[name] = lane[name][k:]
        f = self._formation
        f.role, f.platoon_id = f.role[k:], f.platoon_id[k:]
        f.join_since_s, f.retry_at_s = f.join_since_s[k:], f.retry_at_s[k:]
        self._in_contact = self._in_contact[k:]
        self._in_contact[:1] = False
