"""CAV node: one connected automated vehicle running the corrected platooning controller.

It receives its radar and localisation (/vehicle_<id>/sensing), the coordinator's commands
(/vehicle_<id>/command) and the V2V beacons of the vehicle ahead (/vehicle_<ahead>/beacon, a
subscription made when that vehicle becomes the one ahead); it runs `CavAgent.step` (the channel
model, graceful degradation, the controller under every constraint), moves itself, and
broadcasts its beacon on /vehicle_<id>/beacon. Lockstep: one step per sensing message, once
every command the world announced and the beacon of a connected vehicle ahead for that step have
arrived (the channel then decides, as in the embedded engine, whether it was received). Real
time: one step per wall-clock tick on the freshest data the radio let through; radar-only
control when V2V goes stale, a safe stop if the sensing does. Until its vehicle enters the road
it sends hellos (beacons with seq 0). With the run's keys (`--keys`) it signs its beacons and
parameters, and takes only the world's signed sensing, the coordinator's signed commands and the
vehicle ahead's signed beacons (`platoon_msgs_py.trust`).

Run one by hand (the world waits for it): platoon cav --scenario S.yaml --id 7
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any

import rclpy
from platoon_msgs.msg import PlatoonCommand, V2VBeacon  # type: ignore[attr-defined]
from platoon_msgs.msg import Sensing as SensingMsg  # type: ignore[attr-defined]
from platoon_msgs.msg import VehicleParams as VehicleParamsMsg  # type: ignore[attr-defined]
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.parameter import Parameter

from nodes.common import (
    Mode,
    PlatoonNode,
    Signatures,
    describe,
    ensure_loopback,
    load_config,
    ros_arguments,
    run_nodes,
)
from platoon.agents.cav import CavAgent
from platoon.agents.radio import RealtimeRadio
from platoon.agents.screening import BeaconScreen, Refusal
from platoon.behaviour.stability import stabilised
from platoon.comms.channel import V2V_BOOKS_PREFIX, V2vCounts
from platoon.engine import Overrides, V2x
from platoon.errors import UsageError
from platoon.model.params import Model
from platoon.scenario.schema import SPEC_CONTROLLER, SPEC_VEHICLE, Num, num
from platoon.security import COORDINATOR, WORLD, MessageKind, vehicle_principal
from platoon.types import Command, Sensing, VehicleClass, VehicleParams
from platoon_msgs_py import topics
from platoon_msgs_py.channels import BEACONS, COMMAND, SENSING, VEHICLE_PARAMS
from platoon_msgs_py.convert import InvalidMessageError
from platoon_msgs_py.trust import Trust
from tools.cli import VEHICLE_ID_MAX, ArgumentParser, usage_errors, vehicle_id

HELLO_PERIOD_S = 0.2
AHEAD_SUBSCRIPTIONS = 3  #: beacon subscriptions a CAV keeps (the vehicle ahead and recent ones)
#: The tunable parameters: name -> (description, range; the scenario's where it has one).
PARAMETERS: dict[str, tuple[str, Num]] = {
    "time_gap_s": ("h_des, s (eq 11)", num(SPEC_CONTROLLER["time_gap_s"])),
    "gain_per_s": ("lambda > 0, 1/s (eq 12)", num(SPEC_CONTROLLER["gain_per_s"])),
    "mass_kg": ("vehicle mass, kg (eqs 1-6)", num(SPEC_VEHICLE["mass_kg"])),
    "power_kw": ("engine power, kW (eq 1)", num(SPEC_VEHICLE["power_kw"])),
    "stale_after_s": (
        "real time: a safe stop when the sensing (radar) is older than this, s",
        Num(0.5, lo=0.0, hi=60.0, above=True),
    ),
}


class CavNode(PlatoonNode):
    """One CAV: a thin shell around `CavAgent`."""

    def __init__(
        self,
        vehicle_id: int,
        model: Model,
        mode: Mode,
        v2x: V2x | None = None,
        seed: int = 1,
        trust: Trust | None = None,
        **kwargs: object,
    ) -> None:
        super().__init__(
            f"cav_{vehicle_id}", namespace=topics.vehicle_namespace(vehicle_id), **kwargs
        )  # type: ignore[arg-type]
        self._declare_parameters(vehicle_id, model, mode)
        get = self.get_parameter
        overrides = Overrides(
            mass_kg=float(get("mass_kg").value),
            power_kw=float(get("power_kw").value),
            time_gap_s=float(get("time_gap_s").value),
            gain_per_s=float(get("gain_per_s").value),
        )
        model, why = stabilised(overrides.apply(model))
        if why is not None:
            self.get_logger().warning(f"vehicle {vehicle_id}: {why}")
        self.mode = mode
        self.signatures = Signatures(self, trust, mode is Mode.LOCKSTEP, model.step_s)
        self.agent = CavAgent.create(vehicle_id, model, v2x, seed)
        self.radio = RealtimeRadio(vehicle_id, self.agent.v2x.channel, seed, model.step_s)
        self.stale_after_s = float(get("stale_after_s").value)
        self._ahead_subs: dict[int, Any] = {}  # beacon subscriptions, by sender (a few recent)
        self.screen = BeaconScreen()
        self._sensing_step: int | None = None  # the newest sensing's step
        self.done = False
        self._pending: dict[int, Sensing] = {}  # lockstep: sensing by step, not yet answered
        self._answered: tuple[int, V2VBeacon] | None = None  # (step, beacon) last sent
        self._pending_commands: dict[int, Command] = {}
        self._latest_sensing: tuple[float, Sensing] | None = None
        lockstep = mode is Mode.LOCKSTEP
        self._beacon_pub = self.create_publisher(
            V2VBeacon, BEACONS.relative, BEACONS.profile(lockstep)
        )
        self.create_subscription(
            SensingMsg, SENSING.relative, self._on_sensing, SENSING.profile(lockstep)
        )
        self.create_subscription(
            PlatoonCommand, COMMAND.relative, self._on_command, COMMAND.profile(lockstep)
        )
        # The parameters this vehicle runs with, latched: the world's referee, the coordinator,
        # the measures and the plots take them from here (one source of truth).
        self._params_pub = self.create_publisher(
            VehicleParamsMsg, VEHICLE_PARAMS.relative, VEHICLE_PARAMS.profile(lockstep)
        )
        params = VehicleParams(
            vehicle_id,
            model.vehicle.mass_kg,
            model.vehicle.power_kw,
            model.controller.time_gap_s,
            model.controller.gain_per_s,
            0.0,
        )
        msg = VEHICLE_PARAMS.to_msg(params)
        self._params_pub.publish(self.signatures.sign(msg, MessageKind.VEHICLE_PARAMS, 0.0))
        # The hello: lockstep beacons are reliable and transient local, so one hello reaches
        # the world whenever it matches (repeating it would only fill every reader's history).
        # Real-time beacons are best effort: repeat it on the wall clock until the vehicle
        # enters (sim time stands still until the run starts).
        self._hello_timer = None
        if lockstep:
            self._hello()
        else:
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self._hello_timer = self.create_timer(HELLO_PERIOD_S, self._hello, clock=steady)
            self._tick_timer = self.create_timer(model.step_s, self._tick)

    # ---- parameters ---------------------------------------------------------------------------
    def _declare_parameters(self, vehicle_id: int, model: Model, mode: Mode) -> None:
        """Declare the parameters with their ranges; a bad `-p` override is a `UsageError`."""
        self._step_s = model.step_s
        self._started = False
        self._refusal = ""
        self.add_on_set_parameters_callback(self._check_parameters)
        defaults = {
            "time_gap_s": model.controller.time_gap_s,
            "gain_per_s": model.controller.gain_per_s,
            "mass_kg": model.vehicle.mass_kg,
            "power_kw": model.vehicle.power_kw,
            "stale_after_s": 0.5,
        }
        p = self.declare_parameter
        p("vehicle_id", vehicle_id, describe("this vehicle's id", read_only=True))
        p("mode", str(mode), describe("lockstep or realtime", read_only=True))
        for name, (text, spec) in PARAMETERS.items():
            where = f"cav {vehicle_id}: parameter {name}"
            try:
                p(name, defaults[name], describe(text, range_=(spec.lo, spec.hi)))
            except InvalidParameterTypeException:
                raise UsageError(f"{where}: must be a number with a point (1.0, not 1)") from None
            except InvalidParameterValueException:
                if not self._refusal:  # the descriptor's range refused it, before the callback
                    given = getattr(self, "_parameter_overrides", {}).get(name)
                    got = "" if given is None else f", got {given.value!r}"
                    self._refusal = f"must be {spec.bounds()}{got}"
                raise UsageError(f"{where}: {self._refusal}") from None
        self._started = True

    def _check_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """The on-set callback: ranges (exclusive bounds, NaN), time_gap_s >= step_s, and no
        change after start-up (the agent reads them once)."""
        for param in parameters:
            if param.name not in PARAMETERS or not isinstance(param.value, float | int):
                continue
            spec = PARAMETERS[param.name][1]
            if self._started:
                self._refusal = (
                    f"is read at start-up only (restart the node with -p {param.name}:=VALUE)"
                )
            elif not spec.holds(float(param.value)):
                self._refusal = f"must be {spec.bounds()}, got {param.value!r}"
            elif param.name == "time_gap_s" and param.value < self._step_s:
                self._refusal = (
                    f"must be at least step_s = {self._step_s:g} s (explicit-step stability), "
                    f"got {param.value!r}"
                )
            else:
                continue
            return SetParametersResult(successful=False, reason=self._refusal)
        return SetParametersResult(successful=True)

    # ---- inputs -------------------------------------------------------------------------------
    def _on_command(self, msg: PlatoonCommand) -> None:
        if self.signatures.refused(msg, MessageKind.COMMAND, COORDINATOR, COMMAND.relative):
            return
        try:
            command = COMMAND.from_msg(msg)
        except InvalidMessageError as exc:
            self.get_logger().warning(f"ignored a bad command: {exc}")
            return
        if (
            command.vehicle_id != self.agent.vehicle_id
            or command.seq <= self.agent.commands_applied
        ):
            return
        self._pending_commands[command.seq] = command
        if self.mode is Mode.LOCKSTEP:
            self._try_step()  # commands take effect at the step the world says they belong to

    def _apply_commands(self, up_to: int) -> None:
        """Apply the pending commands numbered up to `up_to`, in order."""
        while self.agent.commands_applied < up_to:
            nxt = self._pending_commands.pop(self.agent.commands_applied + 1, None)
            if nxt is None:
                return
            self.agent.apply(nxt)

    def _on_sensing(self, msg: SensingMsg) -> None:
        if self.signatures.refused(msg, MessageKind.SENSING, WORLD, SENSING.relative):
            return
        try:
            sensing = SENSING.from_msg(msg)
        except InvalidMessageError as exc:
            self.get_logger().warning(f"ignored bad sensing: {exc}", throttle_duration_sec=5.0)
            return
        if sensing.vehicle_id != self.agent.vehicle_id:
            return
        self.signatures.clock_s = max(self.signatures.clock_s, sensing.stamp_s)
        self._sensing_step = max(self._sensing_step or 0, sensing.step)
        if not sensing.on_road:
            if not self.done:
                self._report_radio()
            self.done = True
            return
        if self.mode is Mode.LOCKSTEP:
            self._pending[sensing.step] = sensing
            self._try_step()
        else:
            self._latest_sensing = (time.monotonic(), sensing)

    def _report_radio(self) -> None:
        """The radio's books, one line on stdout (the launcher adds them up for summary.json)."""
        books = V2vCounts()
        books.merge(self.agent.v2v)
        books.merge(self.radio.counts)
        books.rejected = dict(self.screen.refused)
        for why, n in self.signatures.counts().items():
            books.rejected[why] = books.rejected.get(why, 0) + n
        print(V2V_BOOKS_PREFIX + json.dumps(books.to_json(self.agent.vehicle_id)), flush=True)

    def _listen_to(self, sender: int) -> None:
        """Subscribe to the beacons of the vehicle ahead (kept for a few recent ones: vehicles
        ahead change with lane changes; lockstep history gives the window on subscribing)."""
        if sender <= 0 or sender in self._ahead_subs:
            return
        while len(self._ahead_subs) >= AHEAD_SUBSCRIPTIONS:
            oldest = next(iter(self._ahead_subs))
            self.destroy_subscription(self._ahead_subs.pop(oldest))
            self.radio.forget(set(self._ahead_subs))
        lockstep = self.mode is Mode.LOCKSTEP
        self._ahead_subs[sender] = self.create_subscription(  # best effort takes either QoS
            V2VBeacon,
            BEACONS.topic_for(sender),
            lambda msg, sender=sender: self._on_beacon(sender, msg),
            BEACONS.profile(lockstep),
        )

    def _on_beacon(self, sender: int, msg: V2VBeacon) -> None:
        try:
            beacon = BEACONS.from_msg(msg)
        except InvalidMessageError as exc:
            self.screen.refuse(Refusal.MALFORMED)
            self.get_logger().warning(f"ignored a bad beacon: {exc}", throttle_duration_sec=5.0)
            return
        current = self._sensing_step
        if self.mode is not Mode.LOCKSTEP and current is not None:  # real time: the clock's
            # step, not that of the newest sensing, which a starved process may take late
            current = max(current, int(self.get_clock().now().nanoseconds * 1e-9 / self._step_s))
        if not self.screen.admits(beacon, sender, current):
            return
        newest = self._sensing_step or 0
        if self.mode is Mode.LOCKSTEP and beacon.step + self.agent.window_steps <= newest:
            return  # older than any step it could still serve (history of a new subscription)
        if self.signatures.refused(
            msg, MessageKind.BEACON, vehicle_principal(sender), BEACONS.topic_for(sender)
        ):
            return
        if self.mode is Mode.LOCKSTEP:
            self.agent.receive(beacon)
            self._try_step()
        else:
            self.radio.receive(beacon, time.monotonic(), self.agent.position_m)

    # ---- lockstep -----------------------------------------------------------------------------
    def _hello(self) -> None:
        if self.agent.spawned:
            if self._hello_timer is not None:
                self._hello_timer.cancel()
            return
        self._publish_beacon(self.agent.beacon(0, 0.0))

    def _publish_beacon(self, beacon: Any) -> V2VBeacon:
        msg = self.signatures.sign(BEACONS.to_msg(beacon), MessageKind.BEACON, beacon.stamp_s)
        self._beacon_pub.publish(msg)
        return msg

    def _try_step(self) -> None:
        """Answer the pending sensing in step order, each once its commands have arrived."""
        while self._pending:
            step = min(self._pending)
            if self._answered is not None and step <= self._answered[0]:
                self._pending.pop(step)  # the world re-sent a step: answer it again, once
                if step == self._answered[0]:
                    self._beacon_pub.publish(self._answered[1])
                continue
            sensing = self._pending[step]
            self._apply_commands(up_to=sensing.command_seq)
            if sensing.ahead_connected:
                self._listen_to(sensing.ahead_id)
            if not self.agent.ready_for(sensing):
                return
            del self._pending[step]
            self._answered = (step, self._publish_beacon(self.agent.step(sensing)))

    # ---- real time ----------------------------------------------------------------------------
    def _tick(self) -> None:
        """One step per step_s of the clock (the world's /clock, which runs at wall rate) on the
        freshest data: the newest beacon of the vehicle ahead that the radio let through, else
        the radar moved on to now; past `stale_after_s` (wall) without sensing, a safe stop.
        While the platform's watchdog drives, take its state and beacon it (the hand-back)."""
        latest = self._latest_sensing
        if latest is None:
            return
        now = time.monotonic()
        received, sensing = latest
        now_s = self.get_clock().now().nanoseconds * 1e-9
        self._apply_commands(up_to=sensing.command_seq)  # those the world announced, in order
        if sensing.fallback:
            self._publish_beacon(self.agent.adopt(sensing, now_s))
            return
        self.agent.odometry(sensing, now_s)
        if sensing.valid and sensing.ahead_connected:  # a beacon of anything else is refused
            self._listen_to(sensing.ahead_id)
        self.radio.tick(self.agent.seq)
        self.agent.stop_safely(now - received > self.stale_after_s)
        spacing = sensing.own_position_m + sensing.spacing_m - self.agent.position_m
        newest = self.radio.newest(sensing.ahead_id, now) if sensing.ahead_connected else None
        beacon = self.agent.step(sensing, spacing_m=spacing, now_s=now_s, v2v=newest)
        self._publish_beacon(beacon)


def build_parser() -> ArgumentParser:
    """`platoon cav`'s arguments (bad ones: one line, exit 2)."""
    parser = ArgumentParser(prog="platoon cav", description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--scenario", required=True, help="the run's scenario YAML")
    parser.add_argument(
        "--id",
        type=vehicle_id,
        nargs="+",
        required=True,
        dest="ids",
        help=f"vehicle id(s) to host in this process (1..{VEHICLE_ID_MAX})",
    )
    parser.add_argument("--mode", choices=[m.value for m in Mode], default=Mode.LOCKSTEP.value)
    parser.add_argument(
        "--exit-when-done",
        action="store_true",
        help="exit once every hosted vehicle has left the road",
    )
    parser.add_argument(
        "--keys", help="the run's key directory (`platoon keys`): sign and verify (default: off)"
    )
    return parser


@usage_errors
def main(argv: list[str] | None = None) -> int:
    """`platoon cav`: one or more CAV nodes in this process."""
    ensure_loopback()
    args_without_ros = ros_arguments(sys.argv if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(args_without_ros[1:] if argv is None else args_without_ros)
    if len(set(args.ids)) != len(args.ids):
        parser.error("argument --id: a vehicle id is given twice")
    config = load_config(args.scenario)
    trusts = {
        vid: Trust.load(args.keys, vehicle_principal(vid), config.v2x.security) for vid in args.ids
    }
    rclpy.init(args=argv)
    use_sim_time = Parameter("use_sim_time", Parameter.Type.BOOL, True)
    cavs: list[CavNode] = []
    try:
        for vid in args.ids:
            cavs.append(
                CavNode(
                    vid,
                    config.model_of(vid, VehicleClass.CAV),
                    Mode(args.mode),
                    config.v2x,
                    config.seed,
                    trusts[vid],
                    parameter_overrides=[use_sim_time],
                )
            )
    except UsageError:  # a bad -p override: nothing ran; leave ROS as we found it
        for cav in cavs:
            cav.destroy_node()
        rclpy.try_shutdown()
        raise

    def drive(executor: rclpy.executors.Executor) -> int:
        while rclpy.ok() and not (args.exit_when_done and all(c.done for c in cavs)):
            executor.spin_once(timeout_sec=0.1)
        return 0

    return run_nodes(cavs, drive)
