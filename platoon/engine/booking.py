"""What a run books: trips, fuel (eqs 15-17, drag fit of models.md s4), trajectories,
collisions, the result, and the CAVs' reported end-of-step states."""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from platoon.behaviour.planner import FleetPlanner
from platoon.engine.config import SimConfig
from platoon.model.fuel import engine_power_kw, fuel_rate_lps, platoon_drag_ratio
from platoon.model.params import Model
from platoon.road.corridor import Corridor
from platoon.road.traffic import Columns, Neighbours

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

TRIP_DTYPE = np.dtype(
    [
        ("vehicle_id", np.int64),
        ("vehicle_class", np.int64),
        ("origin", np.int64),  #: index into Corridor.origins
        ("destination", np.int64),  #: index into Corridor.destinations (the planned one)
        ("entry_time_s", np.float64),
        ("exit_time_s", np.float64),
        ("travel_time_s", np.float64),
        ("delay_s", np.float64),  #: eq 18
        ("fuel_l", np.float64),  #: with the drag reduction if `fuel.drag_reduction` is on
        ("fuel_drag_on_l", np.float64),  #: with the drag reduction whatever the switch says
        ("entry_wait_s", np.float64),  #: queued at the origin before entering
        ("distance_m", np.float64),
        ("missed_exit", np.bool_),
    ]
)

#: One trip as booked (the fields of TRIP_DTYPE, in order).
TripRow = tuple[int, int, int, int, float, float, float, float, float, float, float, float, bool]

TRAJECTORY_DTYPE = np.dtype(
    [
        ("time_s", np.float64),
        ("vehicle_id", np.int64),
        ("vehicle_class", np.int64),
        ("lane", np.int64),
        ("position_m", np.float64),
        ("speed_mps", np.float64),
        ("accel_mps2", np.float64),
        ("gap_m", np.float64),
        ("spacing_error_m", np.float64),  #: eq 11 against the vehicle's own h_des; nan if RPA
        ("fuel_rate_lps", np.float64),
        ("platoon_id", np.int64),
        ("role", np.int64),
    ]
)


@dataclass
class Result:
    """What a run produced."""

    trips: NDArray[np.void]  #: TRIP_DTYPE rows, one per vehicle that left
    trajectories: NDArray[np.void]  #: TRAJECTORY_DTYPE rows (state at t after lane changes and
    #: formation), if recorded
    collisions: int  #: new bumper contacts in a lane, plus overruns of an acceleration lane's end
    steps: int
    vehicle_updates: int  #: sum over steps of the vehicles on the road
    arrived: int  #: demand arrivals so far (queued or entered)
    on_road_at_end: int
    queued_at_end: int
    min_gap_m: float  #: smallest bumper gap between consecutive vehicles of a lane
    lane_changes: int
    missed_exits: int


@dataclass(frozen=True)
class ReportedState:
    """A CAV's own account of its state at the end of a step (its V2V beacon)."""

    position_m: float
    speed_mps: float
    accel_mps2: float
    role: int
    platoon_id: int
    link_mode: int = 0  #: `platoon.behaviour.degradation.LinkMode`


def apply_reported(
    reported: Mapping[int, ReportedState],
    vehicle_id: IntArray,
    position_m: FloatArray,
    speed_mps: FloatArray,
    accel_mps2: FloatArray,
    role: IntArray,
    platoon_id: IntArray,
    link_mode: IntArray,
) -> None:
    """Give the vehicles in `reported` (the CAVs of a distributed run, by id) the end-of-step
    state, role, platoon and link mode they report, in place."""
    for i, vid in enumerate(vehicle_id.tolist()):
        state = reported.get(vid)
        if state is not None:
            position_m[i], speed_mps[i], accel_mps2[i] = (
                state.position_m,
                state.speed_mps,
                state.accel_mps2,
            )
            role[i], platoon_id[i] = state.role, state.platoon_id
            link_mode[i] = state.link_mode


class BookingMixin:
    """The engine's books (mixed into `Simulation`, which owns these attributes)."""

    config: SimConfig
    model: Model
    corridor: Corridor
    planner: FleetPlanner
    platoon_lanes: tuple[int, ...]
    step_index: int
    collisions: int
    min_gap_m: float
    lane_changes: int
    missed_exits: int
    _vehicle_updates: int
    _arrival_index: int
    _queues: list[deque[int]]
    _v: Columns
    _ramp_end: FloatArray
    _dest_x: FloatArray
    _end_dest: int
    _trips: list[
        tuple[int, int, int, int, float, float, float, float, float, float, float, float, bool]
    ]
    _trajectory_chunks: list[NDArray[np.void]]

    @property
    def time_s(self) -> float:
        """Sim time at the start of the next step."""
        return self.step_index * self.model.step_s

    def _take(self, keep: NDArray[np.int64] | BoolArray) -> None:
        raise NotImplementedError

    @property
    def _books_drag_fuel(self) -> bool:
        """`fuel_drag_on_l` is booked (else trips carry NaN there)."""
        return self.model.fuel.drag_reduction or self.config.book_both_fuels

    def _fuel_rates(
        self, nb: Neighbours, v: FloatArray, a: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Fuel rate without and with the platoon drag reduction (models.md s4). The reduction
        changes only the fuel booked, not the motion, so one run gives both of a study's drag
        switches; `fuel_l` books the one the switch selects."""
        m, s = self.model, self._v
        rate = self._fuel_rate(v, a, None, s["group"])
        rate_drag = rate
        if not (m.fuel.drag_reduction or self.config.book_both_fuels):
            return rate, rate
        if self.platoon_lanes and v.size:
            pid = s["platoon_id"]
            same_front = (nb.leader >= 0) & (pid > 0) & (pid == pid[np.maximum(nb.leader, 0)])
            if same_front.any():
                same_rear = np.concatenate(([False], same_front[:-1]))
                rear_gap = np.concatenate(([np.inf], nb.gap_m[:-1]))
                cut = np.flatnonzero(same_front | same_rear)  # only members' fuel changes
                drag = platoon_drag_ratio(
                    nb.gap_m[cut],
                    same_front[cut],
                    rear_gap[cut],
                    same_rear[cut],
                    m.vehicle.length_m,
                )
                rate_drag = rate.copy()
                rate_drag[cut] = self._fuel_rate(v[cut], a[cut], drag, s["group"][cut])
        return (rate_drag if m.fuel.drag_reduction else rate), rate_drag

    def _fuel_rate(
        self, v: FloatArray, a: FloatArray, drag: FloatArray | None, group: IntArray
    ) -> FloatArray:
        """VT-CPFM (eqs 15-17) of each vehicle with its own type's vehicle parameters."""
        fuel, road = self.model.fuel, self.model.road
        planners = self.planner.planners
        ratio: FloatArray | float = 1.0 if drag is None else drag
        if len(planners) == 1:
            return fuel_rate_lps(
                engine_power_kw(v, a, planners[0].model.vehicle, road, ratio), fuel
            )
        out = np.empty(v.size)
        for g, planner in enumerate(planners):
            idx = np.flatnonzero(group == g)
            if idx.size:
                r = 1.0 if drag is None else drag[idx]
                power = engine_power_kw(v[idx], a[idx], planner.model.vehicle, road, r)
                out[idx] = fuel_rate_lps(power, fuel)
        return out

    def result(self) -> Result:
        """What has been produced so far."""
        traj = (
            np.concatenate(self._trajectory_chunks)
            if self._trajectory_chunks
            else np.zeros(0, TRAJECTORY_DTYPE)
        )
        return Result(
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

    # ---- leaving, collisions, records ---------------------------------------------------------
    def _leave(self) -> None:
        """Book and remove the vehicles at their destination; one not in lane 0 at its diverge
        misses the exit and drives on to the corridor end."""
        s, now = self._v, self.time_s
        x, dest, lane = s["position_m"], s["destination"], s["lane"]
        if x.size == 0 or x.max() < self._dest_x.min():
            return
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
                    float(s["fuel_drag_on_l"][i]) if self._books_drag_fuel else np.nan,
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
