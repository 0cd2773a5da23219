"""What a run books: trips, fuel (eqs 15-17, drag fit of models.md s4), trajectories,
collisions, the result, and the CAVs' reported end-of-step states."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoon.behaviour.planner import FleetPlanner
from platoon.engine.config import SimConfig
from platoon.model.dynamics import grade_resistance_n
from platoon.model.jit import compiled
from platoon.model.params import AIR_DENSITY_KG_M3, GRAVITY_MPS2, KMH_PER_MPS, Fuel, Model
from platoon.road.corridor import Corridor
from platoon.road.traffic import Columns, Neighbours
from platoon.types import Role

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


@dataclass(frozen=True)
class JoinBooks:
    """How platoons formed over a run, from the roles each step ended with (the engine's own
    formation, or what the CAVs of a distributed run report)."""

    attempts: int = 0  #: a CAV began a join (its role became JOINING)
    joined: int = 0  #: a join closed (JOINING -> FOLLOWER)
    follower_s: float = 0.0  #: vehicle-seconds CAVs spent as platoon followers
    cav_s: float = 0.0  #: vehicle-seconds of CAVs on the road

    @property
    def follower_share(self) -> float:
        """The share of CAV time spent as a follower (nan without CAVs)."""
        return self.follower_s / self.cav_s if self.cav_s > 0 else float("nan")

    def booked(
        self, role_before: IntArray, role: IntArray, cav: BoolArray, dt: float
    ) -> JoinBooks:
        """These books after one step whose roles went from `role_before` to `role`."""
        joining, follower = int(Role.JOINING), int(Role.FOLLOWER)
        now_joining, was_joining = role == joining, role_before == joining
        return JoinBooks(
            self.attempts + int(np.count_nonzero(now_joining & ~was_joining)),
            self.joined + int(np.count_nonzero((role == follower) & was_joining)),
            self.follower_s + dt * int(np.count_nonzero(role == follower)),
            self.cav_s + dt * int(np.count_nonzero(cav)),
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
    joins: JoinBooks = field(default_factory=JoinBooks)  #: platoon formation over the run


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
    motion: bool = True,
) -> None:
    """Give the vehicles in `reported` (the CAVs of a distributed run, by id) the end-of-step
    state (unless not `motion`: the world moved them), role, platoon and link mode they
    report, in place."""
    for i, vid in enumerate(vehicle_id.tolist()):
        state = reported.get(vid)
        if state is not None:
            if motion:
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
    joins: JoinBooks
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
    _fuel_table: FloatArray  #: `_vt_cpfm`'s constants, a row per vehicle type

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
        switches; `fuel_l` books the one the switch selects. Kernels with the arithmetic of
        `fuel.engine_power_kw` and `fuel.fuel_rate_lps` (each vehicle with its own type's
        parameters): `_vt_cpfm`; for the members, `_drag_inputs`, numpy's power (that of
        `fuel.platoon_drag_ratio`, not the C library's), `_vt_cpfm_drag`."""
        m, s = self.model, self._v
        planners = self.planner.planners
        if len(self._fuel_table) != len(planners):
            self._fuel_table = np.array([_vt_cpfm_row(p.model, m.fuel) for p in planners])
        group = s["group"]
        rate = np.empty(v.size)
        compiled(_vt_cpfm)(group, self._fuel_table, v, a, rate)
        rate_drag = rate
        if not (m.fuel.drag_reduction or self.config.book_both_fuels):
            return rate, rate
        if self.platoon_lanes and v.size:
            cut, x = np.empty(v.size, np.int64), np.empty((2, v.size))
            has = np.empty((2, v.size), bool)
            k = compiled(_drag_inputs)(
                nb.leader, s["platoon_id"], nb.gap_m, m.vehicle.length_m, cut, x, has
            )
            if k:  # only members' fuel changes
                power = np.stack((x[0, :k] ** -0.727, x[1, :k] ** -2.74))
                rate_drag = rate.copy()
                compiled(_vt_cpfm_drag)(
                    group, self._fuel_table, v, a, cut[:k], power, has[:, :k], rate_drag
                )
        return (rate_drag if m.fuel.drag_reduction else rate), rate_drag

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
            joins=self.joins,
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
        n = s["position_m"].size
        if n == 0:
            return
        contact = np.empty(n, bool)
        min_gap, paired, new = compiled(_contacts)(
            s["position_m"], s["lane"], s["length_m"], self._ramp_end, s["in_contact"], contact
        )
        if paired:
            self.min_gap_m = min(self.min_gap_m, min_gap)
        self.collisions += new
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


def _vt_cpfm_row(model: Model, fuel: Fuel) -> list[float]:
    """One vehicle type's constants of `_vt_cpfm`, each as `fuel.engine_power_kw` computes it
    (Python floats, left to right; drag ratio 1)."""
    veh, road = model.vehicle, model.road
    cos_theta = 1.0 / math.sqrt(1.0 + road.grade**2)
    return [
        0.5
        * AIR_DENSITY_KG_M3
        * veh.drag_coefficient
        * 1.0
        * road.altitude_factor
        * veh.frontal_area_m2,
        veh.mass_kg * GRAVITY_MPS2 * cos_theta * road.rolling_c0,
        veh.rolling_c1_h_per_km,
        veh.rolling_c2,
        grade_resistance_n(veh, road),
        veh.rotating_mass_factor * veh.mass_kg,
        1000.0 * veh.driveline_efficiency,
        fuel.alpha0_lps,
        fuel.alpha1_lps_per_kw,
        fuel.alpha2_lps_per_kw2,
        KMH_PER_MPS,
        0.5 * AIR_DENSITY_KG_M3 * veh.drag_coefficient,  # with a drag ratio: then C_h, A_f
        road.altitude_factor,
        veh.frontal_area_m2,
    ]


def _vt_cpfm(group: Any, table: Any, v: Any, a: Any, out: Any) -> None:
    """VT-CPFM-1 of each vehicle (eqs 15-17 corrected): P = F_e v / (1000 eta_d) with
    F_e = R_g + R_r + 1.04 m a + R_a, then alpha0 + alpha1 P + alpha2 P^2 (alpha0 for P < 0)."""
    for q in range(len(v)):
        k = table[group[q]]
        vq = v[q]
        rolling = k[1] * (k[2] * (vq * k[10]) + k[3]) / 1000.0
        power = (k[4] + rolling + k[5] * a[q] + k[0] * vq * vq) * vq / k[6]
        p = power if power > 0.0 or power != power else 0.0
        out[q] = k[7] + k[8] * p + k[9] * p * p


def _drag_inputs(
    leader: Any, pid: Any, gap: Any, length_m: float, cut: Any, x: Any, has: Any
) -> int:
    """The platoon members with a member ahead or behind (`cut`), and the arguments of
    `fuel.follower_drag_ratio` and `rear_drag_ratio` (x = gap / L, at least 0.25; 1 / L
    where that neighbour is absent); returns how many."""
    k = 0
    behind = False  # the vehicle behind (the previous entry) has this one as platoon leader
    for q in range(len(pid)):
        lead = leader[q]
        front = lead >= 0 and pid[q] > 0 and pid[q] == pid[max(lead, 0)]
        if front or behind:
            cut[k], has[0, k], has[1, k] = q, front, behind
            xf = (gap[q] if front else 1.0) / length_m
            xr = (gap[q - 1] if behind else 1.0) / length_m
            x[0, k] = xf if xf > 0.25 or xf != xf else 0.25
            x[1, k] = xr if xr > 0.25 or xr != xr else 0.25
            k += 1
        behind = front
    return k


def _vt_cpfm_drag(
    group: Any, table: Any, v: Any, a: Any, cut: Any, power: Any, has: Any, out: Any
) -> None:
    """`_vt_cpfm` of the members `cut` with their drag ratio (`fuel.platoon_drag_ratio` from
    the powers x^-0.727 and x^-2.74): C_d scaled by r_f r_r, into `out`."""
    for r in range(len(cut)):
        q = cut[r]
        k = table[group[q]]
        front = 1.0 - 0.2175 * power[0, r] if has[0, r] else 1.0
        rear = 1.0 - 0.03 * power[1, r]
        rear = 0.6 if rear < 0.6 else rear  # np.maximum(0.6, r)
        ratio = front * (rear if has[1, r] else 1.0)
        vq = v[q]
        rolling = k[1] * (k[2] * (vq * k[10]) + k[3]) / 1000.0
        aero = k[11] * ratio * k[12] * k[13] * vq * vq
        power_kw = (k[4] + rolling + k[5] * a[q] + aero) * vq / k[6]
        p = power_kw if power_kw > 0.0 or power_kw != power_kw else 0.0
        out[q] = k[7] + k[8] * p + k[9] * p * p


def _contacts(
    x: Any, lane: Any, length: Any, ramp_end: Any, in_contact: Any, contact: Any
) -> tuple[float, bool, int]:
    """Contacts (bumper gap <= 0 to the next vehicle of the lane, or past the end of an
    acceleration lane) into `contact`; returns the smallest bumper gap, whether any two
    vehicles share a lane, and how many contacts are new."""
    n = len(x)
    min_gap, paired, new = math.inf, False, 0
    for q in range(n):
        gap = math.inf
        if q + 1 < n and lane[q + 1] == lane[q]:
            gap = x[q + 1] - length[q + 1] - x[q]
            paired = True
        if gap < min_gap or gap != gap:  # np.min: nan wins
            min_gap = gap
        hit = gap <= 0.0
        if lane[q] < 0 and len(ramp_end) > 0 and x[q] >= ramp_end[-lane[q] - 1]:
            hit = True
        contact[q] = hit
        if hit and not in_contact[q]:
            new += 1
    return min_gap, paired, new
