"""One CAV's on-board logic, as its node runs it: commands in, sensing in, beacon out.

The decision is `MotionPlanner.accel` on arrays of one, so a CAV node and the embedded engines
compute bit-identical motion from the same inputs. Lanes are the world's tactical layer (MOBIL
in a corridor): the CAV takes its lane and any speed cap of that layer from its sensing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from platoon.behaviour.guard import FAR_SPACING_M
from platoon.behaviour.planner import FleetPlanner, integrate
from platoon.model.params import Model
from platoon.types import Beacon, Command, CommandKind, Role, Sensing, controlled_mask


@dataclass
class CavAgent:
    """A connected automated vehicle: its state, its platoon role, and its step."""

    vehicle_id: int
    model: Model
    planner: FleetPlanner  #: of this vehicle's one type, so it plans exactly as the engine does
    position_m: float = 0.0
    speed_mps: float = 0.0
    accel_mps2: float = 0.0
    lane: int = 0
    role: Role = Role.NONE
    platoon_id: int = 0
    platoon_index: int = 0
    catchup_speed_mps: float = 0.0
    commands_applied: int = 0  #: seq of the last command applied
    seq: int = 0
    spawned: bool = False
    actuator_mps2: float = 0.0  #: the acceleration its drivetrain realised over the last step
    #: commands not yet acting (the drivetrain's pure delay), oldest first
    pending_mps2: tuple[float, ...] = ()

    @classmethod
    def create(cls, vehicle_id: int, model: Model) -> CavAgent:
        """A CAV not yet on the road."""
        planner = FleetPlanner([model])
        pending = (0.0,) * planner.max_delay_steps
        return cls(vehicle_id=vehicle_id, model=model, planner=planner, pending_mps2=pending)

    def apply(self, command: Command) -> None:
        """Take a coordinator command (in seq order; an old or repeated one is ignored)."""
        if command.seq <= self.commands_applied:
            return
        self.commands_applied = command.seq
        self.platoon_index = command.platoon_index
        if command.kind is CommandKind.LEAD:
            self.role, self.platoon_id = Role.LEADER, command.platoon_id
        elif command.kind is CommandKind.JOIN:
            self.role, self.platoon_id = Role.JOINING, command.platoon_id
            self.catchup_speed_mps = command.catchup_speed_mps
        elif command.kind is CommandKind.FOLLOW:
            self.role, self.platoon_id = Role.FOLLOWER, command.platoon_id
        elif command.kind is CommandKind.LEAVE:
            self.role, self.platoon_id = Role.NONE, 0
        elif command.kind is CommandKind.CHANGE_LANE:
            self.lane = command.target_lane

    def ready_for(self, sensing: Sensing) -> bool:
        """Lockstep: every command the world says was sent for this step has been applied."""
        return self.commands_applied >= sensing.command_seq

    def spawn(self, sensing: Sensing) -> None:
        """Take the entry state the world gives in the first sensing."""
        if not self.spawned:
            self.position_m, self.speed_mps = sensing.own_position_m, sensing.own_speed_mps
            self.spawned = True

    def step(
        self, sensing: Sensing, spacing_m: float | None = None, now_s: float | None = None
    ) -> Beacon:
        """Decide and move one step; the beacon of the state one step later.

        Lockstep: the step is the sensing's. Real time: `now_s` is the vehicle's clock at the
        start of the step and `spacing_m` its own estimate of the spacing (from fresher data).
        """
        self.spawn(sensing)
        road = self.model.road
        if sensing.valid:
            spacing = sensing.spacing_m if spacing_m is None else spacing_m
            ahead_v, ahead_a = sensing.ahead_speed_mps, sensing.ahead_accel_mps2
        else:
            spacing, ahead_v, ahead_a = FAR_SPACING_M, self.speed_mps, 0.0
        self.lane = sensing.own_lane  # the world's lane-change layer moved it (localisation)
        controlled = controlled_mask(np.array([self.role], np.int64))
        cap = self.catchup_speed_mps if self.role is Role.JOINING else road.free_speed_mps
        cap = min(cap, sensing.speed_cap_mps)  # a vehicle drifting back to find a gap to its exit
        ideal = self.planner.ideal
        actuator = np.array([self.actuator_mps2])
        pending = np.array([self.pending_mps2]).reshape(1, len(self.pending_mps2))
        plan = self.planner.accel(
            np.zeros(1, np.int64),
            np.array([self.speed_mps]),
            np.array([spacing]),
            np.array([ahead_v]),
            np.array([ahead_a]),
            controlled,
            np.array([cap]),
            np.array([sensing.hold_speed_mps if sensing.hold else np.inf]),
            None if ideal else actuator,
            None if ideal else pending,
        )
        accel = plan.accel_mps2
        if not ideal:  # the drivetrain, exactly as the engine runs it
            accel = self.planner.actuate(np.zeros(1, np.int64), accel, actuator, pending)
            self.actuator_mps2, self.pending_mps2 = float(accel[0]), tuple(pending[0].tolist())
        x, v, a = integrate(
            np.array([self.position_m]),
            np.array([self.speed_mps]),
            accel,
            self.model.step_s,
        )
        self.position_m, self.speed_mps, self.accel_mps2 = float(x[0]), float(v[0]), float(a[0])
        self.seq += 1
        start_s = sensing.step * self.model.step_s if now_s is None else now_s
        return self.beacon(sensing.step + 1, start_s + self.model.step_s)

    def beacon(self, step: int, stamp_s: float) -> Beacon:
        """The V2V beacon of the current state."""
        return Beacon(
            vehicle_id=self.vehicle_id,
            lane=self.lane,
            position_m=self.position_m,
            speed_mps=self.speed_mps,
            accel_mps2=self.accel_mps2,
            length_m=self.model.vehicle.length_m,
            platoon_id=self.platoon_id,
            platoon_index=self.platoon_index,
            role=self.role,
            seq=self.seq,
            stamp_s=stamp_s,
            step=step,
        )
