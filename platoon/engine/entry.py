"""Entry at the origins: arrivals queue, queue heads enter where there is room and how fast.

The entry speed is the highest that meets the RPA steady state and the no-collision guard's
invariant (the entering vehicle could stop behind the vehicle ahead braking as hard).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from platoon.behaviour.planner import FleetPlanner
from platoon.engine.config import SimConfig
from platoon.model.carfollowing import VanAerde
from platoon.model.params import Model
from platoon.road.corridor import Corridor
from platoon.road.demand import Arrivals
from platoon.road.traffic import Columns, IntArray
from platoon.types import VehicleClass


class EntryMixin:
    """The engine's demand side (mixed into `Simulation`, which owns these attributes)."""

    config: SimConfig
    model: Model
    corridor: Corridor
    planner: FleetPlanner
    arrivals: Arrivals
    brake_mps2: float
    platoon_lanes: tuple[int, ...]
    step_index: int
    _v: Columns
    _queues: list[deque[int]]
    _arrival_index: int
    _ramp_start: np.ndarray
    _ramp_end: np.ndarray
    _dest_x: np.ndarray
    _end_dest: int

    def _append(self, new: dict[str, np.ndarray]) -> None:
        raise NotImplementedError

    def _sort(self) -> None:
        raise NotImplementedError

    def _groups_of(self, ids: IntArray, classes: IntArray) -> IntArray:
        raise NotImplementedError

    @property
    def _van_aerde(self) -> VanAerde:
        return self.planner.planners[0].road_van_aerde

    def _can_stop_from_mps(self, k: int, ahead_speed_mps: float, room_m: float) -> float:
        """The highest speed arrival `k` may enter at and still stop `room_m` (beyond s_j)
        behind where the vehicle ahead stops braking as hard: v^2 <= v_l^2 + 2 B room. With a
        drivetrain lag or delay, its virtual vehicle (`platoon.model.actuation`: entering with
        no acceleration and an empty pipeline, w = v + tau_d B, and D dt w further before its
        commands act) must: w <= -B D dt + sqrt((B D dt)^2 + v_l^2 + 2 B room)."""
        b = self.brake_mps2
        reach = ahead_speed_mps**2 + 2.0 * b * room_m
        planner = self.planner.planners[self.group_of(k + 1, int(self.arrivals.vehicle_class[k]))]
        if planner.actuation.ideal:
            return float(np.sqrt(reach)) * 0.999
        lead = b * planner.delay_steps * self.model.step_s
        w = -lead + float(np.sqrt(lead * lead + reach))
        return (w - planner.lag_time_constant_s * b) * 0.999

    def group_of(self, vehicle_id: int, vehicle_class: int) -> int:
        raise NotImplementedError

    def queued_ids(self) -> list[int]:
        """Ids of the vehicles waiting at their origins once this step's arrivals are in (the
        ones that may enter at the coming step among them)."""
        self._arrive(self.step_index * self.model.step_s)
        return [k + 1 for q in self._queues for k in q]

    def upcoming_cav_ids(self) -> list[int]:
        """CAVs that may enter at the coming step (the world waits for their nodes first)."""
        classes = self.arrivals.vehicle_class
        return [vid for vid in self.queued_ids() if classes[vid - 1] == VehicleClass.CAV]

    def _arrive(self, now: float) -> None:
        """Queue the vehicles that arrive during this step at their origin."""
        end = now + self.model.step_s
        t = self.arrivals.time_s
        while self._arrival_index < t.size and t[self._arrival_index] < end:
            k = self._arrival_index
            self._queues[int(self.arrivals.origin[k])].append(k)
            self._arrival_index += 1

    def _entry_speed_mps(
        self, k: int, lane_rear: int, x0_m: float, desired_mps: float, wall_m: float
    ) -> float | None:
        """Speed for arrival `k` entering at `x0_m` behind sorted index `lane_rear` (-1: none),
        or None without room: RPA steady state and the guard's invariant (it could stop behind
        the vehicle ahead braking as hard; for a ramp, before the ramp's end `wall_m`)."""
        m, s = self.model, self._v
        speed = desired_mps
        if wall_m < np.inf:
            room = max(wall_m - x0_m - m.road.jam_spacing_m, 0.0)
            speed = min(speed, self._can_stop_from_mps(k, 0.0, room))
        if lane_rear >= 0:
            spacing = float(s["position_m"][lane_rear]) - x0_m
            room = spacing - m.road.jam_spacing_m
            if room < m.vehicle.length_m:
                return None
            ahead_v = float(s["speed_mps"][lane_rear])
            speed = min(
                speed,
                self._van_aerde.speed_at(spacing),
                self._can_stop_from_mps(k, ahead_v, room),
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
                lo, hi = int(lanes.searchsorted(lane)), int(lanes.searchsorted(lane + 1))
                rear = lo if hi > lo else -1
                speed = self._entry_speed_mps(k, rear, 0.0, self.model.road.free_speed_mps, np.inf)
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
            lo, hi = int(lanes.searchsorted(lane)), int(lanes.searchsorted(lane + 1))
            x0 = float(self._ramp_start[r])
            speed = self._entry_speed_mps(
                q[0],
                lo if hi > lo else -1,
                x0,
                ramp.entry_speed_mps,
                float(self._ramp_end[r]),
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
                "group": self._groups_of(k_arr + 1, self.arrivals.vehicle_class[k_arr]),
            }
        )
        self._sort()

    def _entry_lane(self, k: int, options: dict[int, tuple[float, float]]) -> int:
        """Lane for arrival k at the corridor start: an early exit enters on the right, a CAV on
        dedicated platooning lanes, anyone else where there is most room (ties: the rightmost)."""
        dest = int(self.arrivals.destination[k])
        lanes = sorted(options)
        best = max(speed for speed, _ in options.values())
        near = [lane for lane in lanes if options[lane][0] >= best - 1.0]
        look = self.config.lane_change.exit_lookahead_m_per_lane
        if dest != self._end_dest and self._dest_x[dest] <= (self.corridor.lanes + 1) * look:
            return near[0]
        is_cav = self.arrivals.vehicle_class[k] == VehicleClass.CAV
        if is_cav and self.platoon_lanes and self.config.lane_change.dedicated:
            mine = [lane for lane in lanes if lane in self.platoon_lanes]
            if mine:
                return max(mine, key=lambda lane: (options[lane][1], lane))
        return max(lanes, key=lambda lane: (options[lane][1], -lane))
