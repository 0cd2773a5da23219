"""Traffic-world node: owns the road and sim time, drives every non-CAV, takes each CAV's beacon
as that vehicle's state, senses for every CAV, detects collisions, books the paper's measures.

The road is any corridor (a single lane is a corridor of one lane); the world runs the arrivals
at every origin and lane changing (MOBIL) for every vehicle, CAVs included (the tactical layer
stays with the world; a CAV learns its lane and any gap-seeking speed cap from its sensing).

Lockstep (default): step k + 1 starts only once the coordinator has decided step k and every live
CAV has reported its state for step k + 1, so a run depends only on its scenario and seed. A CAV
that does not answer within the timeout (or never came up) is taken over: the world drives it
as a non-connected vehicle from then on and records a TAKEOVER event. Real time: the same on a
wall-clock timer, with each CAV's latest beacon as its state.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import rclpy
from platoon_msgs.msg import FormationStep as FormationStepMsg  # type: ignore[attr-defined]
from platoon_msgs.msg import Sensing as SensingMsg  # type: ignore[attr-defined]
from platoon_msgs.msg import V2VBeacon, WorldState  # type: ignore[attr-defined]
from platoon_msgs.msg import VehicleParams as VehicleParamsMsg  # type: ignore[attr-defined]
from platoon_msgs.msg import WorldEvent as WorldEventMsg
from rclpy.executors import Executor
from rclpy.parameter import Parameter
from rclpy.time import Time
from rosgraph_msgs.msg import Clock

from nodes.common import (
    DEFAULT_TIMEOUT_S,
    Mode,
    PlatoonNode,
    Signatures,
    announced_overrides,
    describe,
    ensure_loopback,
    load_config,
    ros_arguments,
    run_nodes,
    spin_until,
)
from nodes.fleet import wait_for_fleet
from platoon.agents.intake import BeaconIntake, Taken
from platoon.agents.screening import BeaconScreen, Refusal
from platoon.agents.suspicion import SuspicionBooks
from platoon.agents.watchdog import Verdict, Watchdog
from platoon.agents.world import (
    FLEET_WAIT_S,
    finish,
    sensings,
    snapshot,
    step_events,
)
from platoon.engine import ReportedState, SimConfig, Simulation, planned_cav_ids
from platoon.engine.summary import percentiles_ms, run_summary
from platoon.errors import RunFailedError
from platoon.road.traffic import Neighbours
from platoon.security import COORDINATOR, WORLD, MessageKind, vehicle_principal
from platoon.types import (
    EventKind,
    FormationStep,
    LinkMode,
    VehicleClass,
    WorldEvent,
    WorldSnapshot,
)
from platoon_msgs_py.channels import (
    BEACONS,
    CLOCK,
    FORMATION_STEP,
    SENSING,
    VEHICLE_PARAMS,
    WORLD_EVENTS,
    WORLD_STATE,
)
from platoon_msgs_py.convert import InvalidMessageError
from platoon_msgs_py.trust import Trust
from tools.cli import ArgumentParser, check_parent_dir, seconds, usage_errors
from tools.isolation import (
    GRAPH_CHECK_S,
    LINGER_S,
    WORLD_NODE,
    another_run,
)


class WorldNode(PlatoonNode):
    """The traffic world around one engine (single-lane or corridor)."""

    def __init__(
        self,
        config: SimConfig,
        mode: Mode,
        timeout_s: float,
        trust: Trust | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(WORLD_NODE, **kwargs)
        self.declare_parameter("mode", str(mode), describe("lockstep or realtime", read_only=True))
        self.declare_parameter(
            "cav_timeout_s",
            timeout_s,
            describe("wall time a CAV may take to answer before the world takes it over, s"),
        )
        self.declare_parameter(
            "deadline_steps",
            5,
            describe("real time: steps a CAV may miss before the platform's watchdog brakes it"),
        )
        self.config = config
        self.mode = mode
        self.timeout_s = float(self.get_parameter("cav_timeout_s").value)
        self.sim = Simulation(config)
        self.expected_cavs = set(planned_cav_ids(config))
        self.taken_over: set[int] = set()
        self.fleet_up_s: float | None = None
        self.events: list[WorldEvent] = []
        self._up: set[int] = set()  # CAV nodes seen ready
        self.intake = BeaconIntake(mode is Mode.LOCKSTEP, config.model.step_s)
        self._formation: dict[int, FormationStep] = {}
        self._sensing_pubs: dict[int, Any] = {}
        self._params: set[int] = set()  # CAVs whose announced parameters arrived
        self._graph_checked_s = 0.0
        self._clock_pub = self.create_publisher(Clock, CLOCK.topic, CLOCK.profile())
        self._state_pub = self.create_publisher(
            WorldState, WORLD_STATE.topic, WORLD_STATE.profile()
        )
        self._event_pub = self.create_publisher(
            WorldEventMsg, WORLD_EVENTS.topic, WORLD_EVENTS.profile()
        )
        self.create_subscription(
            FormationStepMsg, FORMATION_STEP.topic, self._on_formation, FORMATION_STEP.profile()
        )
        self.command_seq: dict[int, int] = {}
        self.started_wall_s = 0.0
        self.finished_wall_s = 0.0
        self._entered_at: dict[int, float] = {}
        self._told_goodbye: set[int] = set()
        self._latency_ns: list[int] = []  # V2V beacon latency, CAV -> world (DDS timestamps)
        deadline_s = float(self.get_parameter("deadline_steps").value) * config.model.step_s
        self.watchdog = Watchdog(deadline_s, self.timeout_s)
        self._changes_told = 0  # link-mode changes of the engine published as events so far
        self.screen = BeaconScreen()  # beacons refused, by reason (summary: v2v.rejected)
        self.signatures = Signatures(self, trust, mode is Mode.LOCKSTEP, config.model.step_s)
        self.books = SuspicionBooks()  # refusals told, detections (summary: misbehaviour)

    # ---- trust --------------------------------------------------------------------------------
    def refusals(self) -> dict[str, int]:
        """Every message this node refused, by reason (screen, signatures, plausibility)."""
        counts = dict(self.screen.refused)
        for why, n in self.signatures.counts().items():
            counts[why] = counts.get(why, 0) + n
        return counts

    def _suspect(self, reporter: int, suspect: int, reason: str) -> None:
        detail = self.books.suspect(reporter, suspect, reason, self.sim.time_s)
        if detail is not None:
            self._event(EventKind.MISBEHAVIOUR, suspect, detail)

    # ---- inputs -------------------------------------------------------------------------------
    def _on_beacon(self, vid: int, msg: V2VBeacon, info: Any) -> None:
        try:
            beacon = BEACONS.from_msg(msg)
        except InvalidMessageError as exc:
            self.screen.refuse(Refusal.MALFORMED)
            self.get_logger().warning(f"ignored a bad beacon: {exc}", throttle_duration_sec=5.0)
            return
        if not self.screen.admits(beacon, vid, self.sim.step_index):
            return
        if self.signatures.refused(
            msg, MessageKind.BEACON, vehicle_principal(vid), BEACONS.topic_for(vid)
        ):
            return
        if beacon.distrusted_id:
            self._suspect(vid, beacon.distrusted_id, "its beacons disagree with radar or physics")
        model = self.sim.model_of(vid, VehicleClass.CAV)
        watched = vid in self.watchdog.fallback_since_s
        taken = self.intake.take(vid, beacon, model, time.monotonic(), watched)
        if taken is Taken.STATE and info is not None:
            self._latency_ns.append(info["received_timestamp"] - info["source_timestamp"])
        elif taken is Taken.OLD and self.mode is Mode.LOCKSTEP:  # an honest node never goes back
            self.screen.refuse(Refusal.OLD_STEP)
            self._suspect(0, vid, f"a signed state for step {beacon.step}, already past")
        elif taken is Taken.REFUSED and self.intake.refusal is not None:
            why, detail = self.intake.refusal
            self.screen.refuse(why)  # refused, not a reason to take the vehicle over
            if why is Refusal.EQUIVOCATION:
                self._suspect(0, vid, detail)
            self.get_logger().warning(
                f"refused a beacon of vehicle {vid}: {detail}", throttle_duration_sec=5.0
            )

    def _on_formation(self, msg: FormationStepMsg) -> None:
        if self.signatures.refused(
            msg, MessageKind.FORMATION_STEP, COORDINATOR, FORMATION_STEP.topic
        ):
            return
        try:
            step = FORMATION_STEP.from_msg(msg)
        except InvalidMessageError as exc:
            self.get_logger().warning(f"ignored a bad formation step: {exc}")
            return
        if self.mode is Mode.LOCKSTEP:
            self._formation[step.step] = step
        else:  # real time: the commands a CAV may apply from now on (it applies only these)
            self.command_seq.update(zip(step.vehicle_ids, step.command_seqs, strict=True))

    def _on_params(self, vid: int, msg: Any) -> None:
        """A CAV node's announced parameters: its referee bounds, fuel and measures use them."""
        principal = vehicle_principal(vid)
        if self.signatures.refused(
            msg, MessageKind.VEHICLE_PARAMS, principal, VEHICLE_PARAMS.topic_for(vid), latched=True
        ):
            return
        got = announced_overrides(self, msg, self.config)
        if got is not None and got[0] == vid and vid in self.expected_cavs:
            self.sim.set_overrides(*got)
            self._params.add(got[0])

    # ---- outputs ------------------------------------------------------------------------------
    def sensing_pub(self, vid: int) -> Any:
        pub = self._sensing_pubs.get(vid)
        if pub is None:
            lockstep = self.mode is Mode.LOCKSTEP
            pub = self.create_publisher(
                SensingMsg, SENSING.topic_for(vid), SENSING.profile(lockstep)
            )
            self._sensing_pubs[vid] = pub
            self.create_subscription(  # best effort in real time: takes either QoS
                V2VBeacon,
                BEACONS.topic_for(vid),
                # real time: with the message info, the DDS timestamps of the V2V latency
                (lambda msg, vid=vid: self._on_beacon(vid, msg, None))
                if lockstep
                else (lambda msg, info, vid=vid: self._on_beacon(vid, msg, info)),
                BEACONS.profile(lockstep),
            )
            self.create_subscription(
                VehicleParamsMsg,
                VEHICLE_PARAMS.topic_for(vid),
                lambda msg, vid=vid: self._on_params(vid, msg),
                VEHICLE_PARAMS.profile(),
            )
        return pub

    def _event(self, kind: EventKind, vid: int, detail: str) -> None:
        event = WorldEvent(self.sim.step_index, self.sim.time_s, kind, vid, detail)
        self.events.append(event)
        self._event_pub.publish(WORLD_EVENTS.to_msg(event))
        if kind in (EventKind.TAKEOVER, EventKind.COLLISION, EventKind.FALLBACK):
            self.get_logger().warning(f"{kind.name.lower()} of vehicle {vid}: {detail}")

    def _publish_state(self) -> WorldSnapshot:
        snap = snapshot(self.sim)
        clock = Clock()
        clock.clock = Time(nanoseconds=round(snap.stamp_s * 1e9)).to_msg()
        self._clock_pub.publish(clock)
        self._state_pub.publish(
            self.signatures.sign(WORLD_STATE.to_msg(snap), MessageKind.WORLD_STATE, snap.stamp_s)
        )
        self.signatures.clock_s = snap.stamp_s
        self.intake.world_at(snap)
        told = self.books.refusals_to_tell(self.refusals(), time.monotonic())
        if told is not None:
            self._event(EventKind.REJECTED, 0, told)
        return snap

    def _live_cavs(self, snap: WorldSnapshot) -> list[int]:
        ids = snap.vehicle_id[snap.vehicle_class == VehicleClass.CAV].tolist()
        return [v for v in ids if v not in self.taken_over]

    def ready(self, vid: int) -> bool:
        """A CAV node is up: its hello and its parameters arrived and its sensing subscription
        is in the graph."""
        if vid not in self.intake.hello or vid not in self._params:
            return False
        subs = self.get_subscriptions_info_by_topic(SENSING.topic_for(vid))
        return any(info.node_name == f"cav_{vid}" for info in subs)

    def take_over(self, vid: int, reason: str) -> None:
        """The world drives this CAV from now on."""
        if vid in self.taken_over:
            return
        self.taken_over.add(vid)
        self.sim.take_over(vid)
        self._event(EventKind.TAKEOVER, vid, reason)

    def _say_goodbye(self, vid: int) -> None:
        from platoon.types import Sensing

        self._told_goodbye.add(vid)
        bye = Sensing(
            vid, False, 0, 0.0, 0.0, 0.0, 0.0, self.sim.time_s, self.sim.step_index, on_road=False
        )
        self.sensing_pub(vid).publish(self._sensing_msg(bye))

    def _sensing_msg(self, sensing: Any) -> Any:
        return self.signatures.sign(SENSING.to_msg(sensing), MessageKind.SENSING, sensing.stamp_s)

    # ---- the run ------------------------------------------------------------------------------
    def check_alone(self, executor: Executor) -> None:
        """Fail the run if another run's nodes are on this domain (`tools.isolation`)."""
        now = time.monotonic()
        if now - self._graph_checked_s >= GRAPH_CHECK_S:
            self._graph_checked_s = now
            message = another_run(self.get_node_names_and_namespaces(), self.expected_cavs)
            if message:
                self.get_logger().error(message)
                spin_until(executor, lambda: False, LINGER_S)  # seen by the other run, too
                raise RunFailedError(message)

    def run_lockstep(self, executor: Executor) -> int:
        """Step to the end in lockstep; 0, or 1 if the coordinator stopped answering."""
        self.started_wall_s = time.monotonic()
        while not self.sim.done and rclpy.ok():
            if not self._lockstep_step(executor):
                return 1
        self.finished_wall_s = time.monotonic()
        self._goodbye_all()
        return 0

    def _lockstep_step(self, executor: Executor) -> bool:
        """One step: state out, the coordinator's decision in, sensing out, every beacon in."""
        self.check_alone(executor)
        self._admit(executor)
        view = self.sim.begin_step()
        on_road = self.sim.vehicles
        for vid in on_road["vehicle_id"][on_road["vehicle_class"] == VehicleClass.CAV].tolist():
            if vid not in self.intake.hello and vid not in self.taken_over:
                self.take_over(vid, "its node never came up")
        snap = self._publish_state()
        step = snap.step
        if not spin_until(executor, lambda: step in self._formation, self.timeout_s):
            self.get_logger().error(f"the coordinator did not answer step {step}")
            return False
        formation = self._formation.pop(step)
        self.command_seq.update(zip(formation.vehicle_ids, formation.command_seqs, strict=True))
        live = self._live_cavs(snap)
        for sensing in sensings(self.sim, view, self.command_seq):
            if sensing.vehicle_id in live:
                self.sensing_pub(sensing.vehicle_id).publish(self._sensing_msg(sensing))
        # Reliable, transient-local topics: nothing is re-sent; a node that does not answer in
        # time is down (or hung), and is taken over below.
        spin_until(
            executor,
            lambda: all(self.intake.reported_step(v) == step + 1 for v in live),
            self.timeout_s,
        )
        reported = {}
        for vid in live:
            beacon = self.intake.beacons.get(vid)
            if beacon is None or beacon.step != step + 1:
                self.take_over(
                    vid, f"no plausible beacon for step {step + 1} in {self.timeout_s:g} s"
                )
                continue
            reported[vid] = ReportedState(
                beacon.position_m,
                beacon.speed_mps,
                beacon.accel_mps2,
                beacon.role,
                beacon.platoon_id,
                beacon.link_mode,
            )
        self._finish(view, snap, reported)
        return True

    def _admit(self, executor: Executor) -> None:
        """Lockstep: before a CAV enters, wait (sim time stands still) for its node to be up."""
        for vid in self.sim.upcoming_cav_ids():
            if vid in self.expected_cavs and vid not in self._up:
                self.sensing_pub(vid)
                if spin_until(executor, lambda v=vid: self.ready(v), self.timeout_s):
                    self._up.add(vid)

    def _finish(
        self, view: Neighbours, snap: WorldSnapshot, reported: dict[int, ReportedState]
    ) -> None:
        collisions = self.sim.collisions
        finish(self.sim, view, reported, plant=self.mode is Mode.REALTIME)
        told, self._changes_told = self._changes_told, len(self.sim.link_changes)
        for kind, vid, detail in step_events(self.sim, snap, collisions, told):
            self._event(kind, vid, detail)
            if kind is EventKind.EXIT and vid in self._sensing_pubs:
                self._say_goodbye(vid)

    def _goodbye_all(self) -> None:
        """Tell every CAV node still waiting (on the road, or taken over) that the run is over."""
        for vid in list(self._sensing_pubs):
            if vid not in self._told_goodbye:
                self._say_goodbye(vid)

    def run_realtime(self, executor: Executor) -> int:
        """Step on the wall clock: every tick, each CAV's latest beacon (dead-reckoned to the
        tick) is its state, as the platform's watchdog allows (`platoon.agents.watchdog`)."""
        dt = self.config.model.step_s
        self.sim.models_links = False  # each CAV's radio and clock decide; its beacon says
        self.started_wall_s = time.monotonic()
        next_tick = self.started_wall_s
        while not self.sim.done and rclpy.ok():
            self.check_alone(executor)
            self._admit_realtime()
            view = self.sim.begin_step()
            snap = self._publish_state()
            reported = self._watch(snap, snap.stamp_s + dt)
            fallback = frozenset(self.watchdog.fallback_since_s)
            for s in sensings(self.sim, view, self.command_seq, fallback):
                if s.vehicle_id not in self.taken_over:
                    self.sensing_pub(s.vehicle_id).publish(self._sensing_msg(s))
            self._finish(view, snap, reported)
            next_tick += dt
            wait_s = next_tick - time.monotonic()
            if wait_s > 0.0:
                spin_until(executor, lambda: False, wait_s)
        self.finished_wall_s = time.monotonic()
        self._goodbye_all()
        return 0

    def _watch(self, snap: WorldSnapshot, at_s: float) -> dict[int, ReportedState]:
        """The watchdog's verdict on every live CAV; the states to follow this tick."""
        now, reported = time.monotonic(), {}
        index = {v: i for i, v in enumerate(snap.vehicle_id.tolist())}
        for vid in self._live_cavs(snap):
            if vid not in self.intake.hello and vid not in self.intake.beacons:
                self.take_over(vid, "its node never came up")
                continue
            entered = self._entered_at.get(vid, 0.0)
            seen = self.intake.seen_s.get(vid)
            seen = seen if seen is not None and seen >= entered else None
            if seen is None and now - entered <= self.watchdog.deadline_s:
                continue  # just entered: its first beacon is on its way (the engine drives)
            i = index[vid]
            decision = self.watchdog.decide(
                vid,
                now,
                seen,
                self.intake.beacons.get(vid),
                float(snap.position_m[i]),
                float(snap.speed_mps[i]),
                at_s,
                self.sim.model_of(vid, VehicleClass.CAV),
            )
            verdict = decision.verdict
            if verdict is Verdict.TAKEOVER:
                self.take_over(vid, decision.detail)
            elif verdict is Verdict.FALLBACK:
                self.sim.set_link_mode(vid, LinkMode.FALLBACK, decision.detail)
            elif decision.state is not None:  # REPORT, HANDBACK
                reported[vid] = decision.state
        return reported

    def _admit_realtime(self) -> None:
        for vid in self.sim.upcoming_cav_ids():
            self.sensing_pub(vid)
            self._entered_at[vid] = time.monotonic()

    # ---- results ------------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """The run's measures and bookkeeping (summary.json); `v2v.rejected` has the world's
        refusals (the launcher adds the CAVs')."""
        summary = {
            **run_summary(self.sim, self.finished_wall_s - self.started_wall_s),
            "mode": str(self.mode),
            "cav_nodes_expected": len(self.expected_cavs),
            "fleet_up_s": self.fleet_up_s,  # from the wait's start until every CAV node was up
            "takeovers": sorted(self.taken_over),
            "v2v_latency_ms": percentiles_ms(self._latency_ns),
        }
        summary["v2v"]["rejected"] = dict(sorted(self.refusals().items()))
        summary["misbehaviour"] = self.books.misbehaviour
        summary["signed"] = self.signatures.trust.enabled
        return summary


def build_parser() -> ArgumentParser:
    """`platoon world`'s arguments (bad ones: one line, exit 2)."""
    parser = ArgumentParser(prog="platoon world", description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--scenario", required=True)
    parser.add_argument("--mode", choices=[m.value for m in Mode], default=Mode.LOCKSTEP.value)
    parser.add_argument(
        "--timeout-s",
        type=seconds(0.1, 3600.0),
        default=DEFAULT_TIMEOUT_S,
        help="wall time a CAV (or the coordinator) may take to answer, s",
    )
    parser.add_argument(
        "--startup-timeout-s",
        type=seconds(1.0, 86400.0),
        default=FLEET_WAIT_S,
        help="wall time the CAV nodes have to come up before the run starts, s",
    )
    parser.add_argument("--summary", type=Path, help="write the run's summary.json here")
    parser.add_argument(
        "--keys", help="the run's key directory (`platoon keys`): sign and verify (default: off)"
    )
    parser.add_argument(
        "--recorded",
        action="store_true",
        help="a recorder runs: start only once it listens to every topic",
    )
    return parser


@usage_errors
def main(argv: list[str] | None = None) -> int:
    """`platoon world`: the traffic-world node."""
    ensure_loopback()
    ros_argv = ["platoon-world", *(argv or [])]
    args = build_parser().parse_args(ros_arguments(ros_argv)[1:])
    if args.summary is not None:  # written at the end: its directory must be there now
        check_parent_dir(args.summary, "--summary")
    config = load_config(args.scenario)
    trust = Trust.load(args.keys, WORLD, config.v2x.security)
    rclpy.init(args=ros_argv)
    node = WorldNode(
        config,
        Mode(args.mode),
        args.timeout_s,
        trust,
        parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, False)],
    )
    drive = node.run_lockstep if node.mode is Mode.LOCKSTEP else node.run_realtime

    def run(executor: Executor) -> int:
        node.fleet_up_s = wait_for_fleet(node, executor, args.startup_timeout_s, args.recorded)
        code = drive(executor)
        if args.summary is not None:
            args.summary.write_text(json.dumps(node.summary(), indent=2, sort_keys=True) + "\n")
        return code

    return run_nodes([node], run, message_info=node.mode is Mode.REALTIME)
