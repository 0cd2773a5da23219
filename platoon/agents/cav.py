"""One CAV's on-board logic, as its node runs it: commands, radar and V2V in, beacon out.

The decisions are `perceive` (which beacon of the vehicle ahead has arrived through the
channel, else the radar; the link mode) and `MotionPlanner.accel`, on arrays of one, so a CAV
node and the embedded engine compute bit-identical motion from the same inputs. Lanes are the
world's tactical layer (MOBIL in a corridor): the CAV takes its lane and any speed cap of that
layer from its sensing.

Before using them it judges the beacons of the vehicle ahead (`platoon.behaviour.misbehaviour`:
physics, continuity, its radar, equivocation); a sender it distrusts counts as not heard, so it
drives radar-only through the degradation ladder, says so in its beacons (`distrusted_id`) and
keeps the detections for its node to report. Honest beacons never raise a suspicion, so an
honest run is unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from platoon.behaviour.degradation import (
    Candidates,
    FloatArray,
    IntArray,
    perceive,
    radar_model,
)
from platoon.behaviour.guard import FAR_SPACING_M
from platoon.behaviour.misbehaviour import Detector, RadarFix, reach
from platoon.behaviour.planner import FleetPlanner, integrate
from platoon.comms.channel import Channel, V2vCounts
from platoon.engine.config import V2x
from platoon.model.params import Model
from platoon.types import (
    Beacon,
    Command,
    CommandKind,
    LinkMode,
    Role,
    Sensing,
    controlled_mask,
)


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
    link_head: bool = False  #: heads a platoon cut at a link end: the controller drives it
    catchup_speed_mps: float = 0.0
    commands_applied: int = 0  #: seq of the last command applied
    seq: int = 0
    spawned: bool = False
    actuator_mps2: float = 0.0  #: the acceleration its drivetrain realised over the last step
    #: commands not yet acting (the drivetrain's pure delay), oldest first
    pending_mps2: tuple[float, ...] = ()
    v2x: V2x = field(default_factory=V2x)
    seed: int = 1  #: the run's: the channel's and the radar's draws
    link_mode: LinkMode = LinkMode.COOPERATIVE
    fresh_since: int = -1  #: step from which the V2V data have been fresh (recovering)
    burst_bits: int = 0  #: the receiver's Gilbert-Elliott history (`Channel.advance_burst`)
    link_sender: int = 0  #: the connected vehicle ahead it listens to, and since when
    link_since: int = 0
    v2v: V2vCounts = field(default_factory=V2vCounts)
    #: beacons received, by sender and step (the freshness window of them)
    held: dict[int, dict[int, Beacon]] = field(default_factory=dict)
    own_position_m: dict[int, float] = field(default_factory=dict)  #: by step, the window
    #: lockstep: the radar's vehicle ahead by step, the window (a late beacon meets its step's)
    radar_fixes: dict[int, RadarFix] = field(default_factory=dict)
    distrusted_id: int = 0  #: the sender whose beacons it distrusts now (0: none), beaconed
    detector: Detector = field(init=False)

    def __post_init__(self) -> None:
        self.detector = Detector(self.v2x.plausibility, self.model, self.v2x.radar)

    @property
    def detections(self) -> list[tuple[int, int, str]]:
        """(sender, step, suspicion) of each distrust begun, oldest first (bounded)."""
        return self.detector.detections

    @classmethod
    def create(
        cls, vehicle_id: int, model: Model, v2x: V2x | None = None, seed: int = 1
    ) -> CavAgent:
        """A CAV not yet on the road."""
        v2x = v2x or V2x()
        planner = FleetPlanner([model, radar_model(model, v2x.degradation)])
        pending = (0.0,) * planner.max_delay_steps
        return cls(
            vehicle_id=vehicle_id,
            model=model,
            planner=planner,
            pending_mps2=pending,
            v2x=v2x,
            seed=seed,
        )

    @property
    def window_steps(self) -> int:
        """Steps of beacons that can still be fresh."""
        return self.v2x.degradation.window_steps(self.model.step_s)

    def receive(self, beacon: Beacon) -> None:
        """Keep a beacon (of a vehicle this CAV may need; hellos are not states). A second,
        different beacon of one sender for one step is an equivocation: the first is kept, the
        sender distrusted from this CAV's current step (a claimed future step moves nothing)."""
        if beacon.seq > 0 and beacon.vehicle_id != self.vehicle_id:
            by_step = self.held.setdefault(beacon.vehicle_id, {})
            first = by_step.setdefault(beacon.step, beacon)
            if first != beacon:
                now = max(self.own_position_m, default=beacon.step)
                self.detector.equivocation(beacon.vehicle_id, now)

    def holds(self, vehicle_id: int, step: int) -> bool:
        """Lockstep: the beacon of `vehicle_id` for `step` has arrived."""
        return step in self.held.get(vehicle_id, {})

    def apply(self, command: Command) -> None:
        """Take a coordinator command (in seq order; an old or repeated one is ignored)."""
        if command.seq <= self.commands_applied:
            return
        self.commands_applied = command.seq
        self.platoon_index = command.platoon_index
        if command.kind is not CommandKind.CHANGE_LANE:
            # a leader told whom to follow heads a platoon cut at a link end (`formation`)
            self.link_head = command.kind is CommandKind.LEAD and command.target_vehicle_id != 0
        if command.kind is CommandKind.LEAD:
            self.role, self.platoon_id = Role.LEADER, command.platoon_id
        elif command.kind is CommandKind.JOIN:
            self.role, self.platoon_id = Role.JOINING, command.platoon_id
            # the vehicle's own limit, whatever the command says (authority stays on board)
            own = self.model.platooning.catchup_speed_factor * self.model.road.free_speed_mps
            self.catchup_speed_mps = min(command.catchup_speed_mps, own)
        elif command.kind is CommandKind.FOLLOW:
            self.role, self.platoon_id = Role.FOLLOWER, command.platoon_id
        elif command.kind is CommandKind.LEAVE:
            self.role, self.platoon_id = Role.NONE, 0
        elif command.kind is CommandKind.CHANGE_LANE:
            self.lane = command.target_lane

    def ready_for(self, sensing: Sensing) -> bool:
        """Lockstep: every command the world says was sent for this step has been applied, and
        the beacon of a connected vehicle ahead for this step has arrived (whether the channel
        delivers it is this CAV's own draw; it must hold it to know)."""
        return self.commands_applied >= sensing.command_seq and (
            not sensing.ahead_connected or self.holds(sensing.ahead_id, sensing.step)
        )

    def spawn(self, sensing: Sensing) -> None:
        """Take the entry state the world gives in the first sensing."""
        if not self.spawned:
            self.position_m, self.speed_mps = sensing.own_position_m, sensing.own_speed_mps
            self.spawned = True

    def step(
        self,
        sensing: Sensing,
        spacing_m: float | None = None,
        now_s: float | None = None,
        v2v: Beacon | None = None,
    ) -> Beacon:
        """Decide and move one step; the beacon of the state one step later.

        Lockstep: the step is the sensing's, the beacons are those held (`receive`). Real time:
        `now_s` is the vehicle's clock at the start of the step, `spacing_m` its radar's
        spacing moved on to now, `v2v` the newest beacon of the vehicle ahead its radio let
        through (`RealtimeRadio`).
        """
        self.spawn(sensing)
        road = self.model.road
        if sensing.valid:
            spacing = sensing.spacing_m if spacing_m is None else spacing_m
            ahead_v, ahead_a = sensing.ahead_speed_mps, sensing.ahead_accel_mps2
        else:
            spacing, ahead_v, ahead_a = FAR_SPACING_M, self.speed_mps, 0.0
        self.lane = sensing.own_lane  # the world's lane-change layer moved it (localisation)
        controlled = controlled_mask(np.array([self.role], np.int64), np.array([self.link_head]))
        group = np.zeros(1, np.int64)
        hold = sensing.hold_speed_mps if sensing.hold else np.inf
        spacing, ahead_v, ahead_a, radar = self._perceive(
            sensing, spacing, ahead_v, ahead_a, None if now_s is None else (now_s, v2v)
        )
        if radar:
            controlled[0], group[0] = True, 1
        if self.link_mode >= LinkMode.SAFE_STOP:
            hold = 0.0
        cap = self.catchup_speed_mps if self.role is Role.JOINING else road.free_speed_mps
        cap = min(cap, sensing.speed_cap_mps)  # a vehicle drifting back to find a gap to its exit
        ideal = self.planner.ideal
        actuator = np.array([self.actuator_mps2])
        pending = np.array([self.pending_mps2]).reshape(1, len(self.pending_mps2))
        plan = self.planner.accel(
            group,
            np.array([self.speed_mps]),
            np.array([spacing]),
            np.array([ahead_v]),
            np.array([ahead_a]),
            controlled,
            np.array([cap]),
            np.array([hold]),
            None if ideal else actuator,
            None if ideal else pending,
        )
        accel = plan.accel_mps2
        if not ideal:  # the drivetrain, exactly as the engine runs it
            accel = self.planner.actuate(group, accel, actuator, pending)
            self.actuator_mps2, self.pending_mps2 = float(accel[0]), tuple(pending[0].tolist())
        x, v, a = integrate(
            np.array([self.position_m]),
            np.array([self.speed_mps]),
            accel,
            self.model.step_s,
        )
        self.position_m, self.speed_mps, self.accel_mps2 = float(x[0]), float(v[0]), float(a[0])
        self.own_position_m[sensing.step + 1] = self.position_m
        self._forget(sensing.step + 1)
        self.seq += 1
        start_s = sensing.step * self.model.step_s if now_s is None else now_s
        return self.beacon(sensing.step + 1, start_s + self.model.step_s)

    def _perceive(
        self,
        sensing: Sensing,
        spacing_m: float,
        ahead_v: float,
        ahead_a: float,
        realtime: tuple[float, Beacon | None] | None,
    ) -> tuple[float, float, float, bool]:
        """`perceive` on this one vehicle: (spacing, speed and accel ahead, radar-only law).

        Lockstep: the channel decides among the held beacons of the window, in steps, as in
        the engine. Real time: the radio has already applied it; the one beacon given is fresh
        if at most `fresh_s` old on the clock, and the steps are this CAV's control ticks.
        The beacons that have arrived are judged first (`_judge`); those of a distrusted sender
        count as not heard, while the sender stays connected, so the ladder degrades.
        """
        v2x, dt, w = self.v2x, self.model.step_s, self.window_steps
        sender = sensing.ahead_id if sensing.ahead_connected else 0
        channel, step = v2x.channel, sensing.step
        found: dict[int, Beacon] = self.held.get(sender, {})
        if realtime is not None:
            now_s, newest = realtime
            channel, step, w = Channel(), self.seq, 1  # the radio applied the channel
            fresh = newest is not None and now_s - newest.stamp_s <= v2x.degradation.fresh_s
            found = {step: newest} if fresh and newest is not None else {}
        cand = Candidates(
            np.zeros((1, w), bool),
            np.zeros((1, w)),
            np.zeros((1, w)),
            np.zeros((1, w)),
            np.full((1, w), np.inf),
        )
        for age in range(w):
            b = found.get(step - age) if sender > 0 else None
            if b is None:
                continue
            cand.present[0, age] = True
            cand.position_m[0, age], cand.speed_mps[0, age] = b.position_m, b.speed_mps
            cand.accel_mps2[0, age] = b.accel_mps2
            own = self.own_position_m.get(step - age) if realtime is None else b.position_m
            if own is not None:
                cand.distance_m[0, age] = abs(b.position_m - own)
        me = np.array([self.vehicle_id], np.int64)
        bad = channel.advance_burst(self.seed, me, step, np.array([self.burst_bits], np.int64))
        self.burst_bits = int(bad[0])
        connected = sender > 0 and (realtime is not None or bool(cand.present[0, 0]))
        upper: tuple[FloatArray, FloatArray] | None = None
        if sender > 0:
            self._judge(sensing, sender, step, channel, bad, cand, found, realtime is not None)
            if self.detector.distrusts(sender, step):
                cand.present[:] = False  # not heard: radar-only through the ladder
            elif realtime is not None and step in found and sensing.valid:
                upper = self._upper_at(sensing, spacing_m, found[step])
        self.distrusted_id = self.detector.distrusted(step)
        p = perceive(
            channel,
            v2x.radar,
            v2x.degradation,
            self.seed,
            step,
            dt,
            me,
            np.array([sender], np.int64),
            np.array([connected]),
            cand,
            bad,
            np.array([int(self.link_mode)], np.int64),
            np.array([self.fresh_since], np.int64),
            np.array([self.position_m]),
            np.array([spacing_m]),
            np.array([ahead_v]),
            np.array([ahead_a]),
            np.array([self.link_sender], np.int64),
            np.array([self.link_since], np.int64),
            -self.planner.min_accel_mps2,
            None if upper is None else upper[0],
            None if upper is None else upper[1],
        )
        self.link_sender, self.link_since = int(p.link_sender[0]), int(p.link_since[0])
        if self.link_mode < LinkMode.SAFE_STOP:
            self.link_mode = LinkMode(int(p.mode[0]))
        self.fresh_since = int(p.fresh_since[0])
        if realtime is None:  # real time: the radio books what arrives
            self.v2v.add(p.sent, p.delivered, p.used_age[p.used_age >= 0])
        elif p.used_age[0] >= 0 and realtime[1] is not None:
            age_steps = round((realtime[0] - realtime[1].stamp_s) / dt)
            self.v2v.add(0, 0, np.array([max(age_steps, 0)], np.int64))
        return (
            float(p.spacing_m[0]),
            float(p.ahead_speed_mps[0]),
            float(p.ahead_accel_mps2[0]),
            bool(p.radar_control[0]),
        )

    def _judge(
        self,
        sensing: Sensing,
        sender: int,
        step: int,
        channel: Channel,
        bad: IntArray,
        cand: Candidates,
        found: dict[int, Beacon],
        realtime: bool,
    ) -> None:
        """Judge the beacons of `sender` that have arrived and were not judged yet, oldest
        first, each against the radar's view of its own step (lockstep: kept for the window,
        so a late beacon meets its step's reading) or of now (real time: the newest only)."""
        fix = None
        if sensing.valid and sensing.ahead_id == sender:
            ahead_m = sensing.own_position_m + sensing.spacing_m
            fix = RadarFix(sender, ahead_m, sensing.ahead_speed_mps, sensing.step, sensing.stamp_s)
        if realtime:
            if step in found:
                self.detector.judge(found[step], step, fix, realtime=True)
            return
        if fix is not None:
            self.radar_fixes[step] = fix
        ages = np.arange(cand.present.shape[1], dtype=np.int64)
        me, them = np.array([self.vehicle_id], np.int64), np.array([sender], np.int64)
        arrived = cand.present[0] & channel.arrives(
            self.seed, self.model.step_s, them, me, step - ages, cand.distance_m[0], bad, step
        )
        newest = self.detector.newest_step(sender)
        for age in ages[::-1].tolist():
            b = found.get(step - age)
            if b is not None and arrived[age] and (newest is None or b.step > newest):
                self.detector.judge(b, step, self.radar_fixes.get(b.step))

    def _upper_at(
        self, sensing: Sensing, spacing_m: float, beacon: Beacon
    ) -> tuple[FloatArray, FloatArray]:
        """Real time: the radar's upper bounds (spacing, speed ahead) carried from the sensing's
        stamp to a newer beacon's at the class's highest acceleration (`perceive`'s cap)."""
        radar, bounds = self.v2x.radar, self.detector.bounds
        top_m = spacing_m + radar.gap_noise_m
        top_mps = sensing.ahead_speed_mps + radar.speed_noise_mps
        lead_s = max(beacon.stamp_s - sensing.stamp_s, 0.0)
        ahead = reach(top_m, top_mps, lead_s, lead_s, bounds)
        return np.array([ahead.position_hi_m]), np.array([ahead.speed_hi_mps])

    def stop_safely(self, radar_lost: bool) -> None:
        """Real time: the radar (the sensing) is lost: a safe stop; back: radar-only control,
        recovering from there."""
        if radar_lost and self.link_mode < LinkMode.SAFE_STOP:
            self.link_mode = LinkMode.SAFE_STOP
        elif not radar_lost and self.link_mode is LinkMode.SAFE_STOP:
            self.link_mode, self.fresh_since = LinkMode.RADAR, -1

    def odometry(self, sensing: Sensing, now_s: float) -> None:
        """Real time: the vehicle's own position and speed are the platform's (the world moves
        the vehicle: `Simulation.finish_step`'s `plant`), carried at its speed to `now_s`."""
        self.spawn(sensing)
        ahead_s = max(now_s - sensing.stamp_s, 0.0)
        self.position_m = sensing.own_position_m + sensing.own_speed_mps * ahead_s
        self.speed_mps = sensing.own_speed_mps

    def adopt(self, sensing: Sensing, now_s: float) -> Beacon:
        """The platform's watchdog drives: take its state (continuous, never a jump), carried
        at its speed to `now_s` on this vehicle's clock, and beacon it, so the world can hand
        control back; the drivetrain starts from rest."""
        self.odometry(sensing, now_s)
        self.accel_mps2 = 0.0
        self.actuator_mps2, self.pending_mps2 = 0.0, (0.0,) * len(self.pending_mps2)
        self.link_mode, self.fresh_since = LinkMode.RADAR, -1
        self.lane = sensing.own_lane
        self.seq += 1
        return self.beacon(sensing.step, now_s)

    def _forget(self, step: int) -> None:
        """Drop what has left the freshness window."""
        oldest = step - self.window_steps
        for by_step in self.held.values():
            for old in [s for s in by_step if s <= oldest]:
                del by_step[old]
        for old in [s for s in self.own_position_m if s <= oldest]:
            del self.own_position_m[old]
        for old in [s for s in self.radar_fixes if s <= oldest]:
            del self.radar_fixes[old]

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
            link_mode=self.link_mode,
            distrusted_id=self.distrusted_id,
        )
