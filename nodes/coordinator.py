"""Coordinator node: dynamic platoon formation for the whole road, lane by lane.

On every /world/state it applies the formation rules (`platoon.agents.coordinator.Coordinator`, the
same rules as the embedded engine), sends each CAV whose role, platoon or place changed a command
on /vehicle_<id>/command, publishes the changed platoons on /platoon/status, and answers the world
with /platoon/formation_step (the lockstep barrier: which vehicles got which command).
With the run's keys it takes only the world's signed states and signs what it sends.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import rclpy
from platoon_msgs.msg import FormationStep as FormationStepMsg  # type: ignore[attr-defined]
from platoon_msgs.msg import PlatoonCommand, PlatoonStatus, WorldState  # type: ignore[attr-defined]
from platoon_msgs.msg import VehicleParams as VehicleParamsMsg  # type: ignore[attr-defined]
from rclpy.parameter import Parameter

from nodes.common import (
    Mode,
    PlatoonNode,
    Signatures,
    announced_overrides,
    describe,
    ensure_loopback,
    load_config,
    ros_arguments,
    run_nodes,
)
from platoon.agents.coordinator import Coordinator
from platoon.engine import SimConfig, planned_cav_ids
from platoon.security import COORDINATOR, WORLD, MessageKind, vehicle_principal
from platoon.types import FormationStep
from platoon_msgs_py.channels import (
    COMMAND,
    FORMATION_STEP,
    STATUS,
    VEHICLE_PARAMS,
    WORLD_STATE,
)
from platoon_msgs_py.convert import InvalidMessageError
from platoon_msgs_py.trust import Trust
from tools.cli import ArgumentParser, usage_errors
from tools.isolation import COORDINATOR_NODE


class CoordinatorNode(PlatoonNode):
    """A thin shell around `Coordinator`."""

    def __init__(
        self,
        coordinator: Coordinator,
        config: SimConfig,
        planned_cav_ids: Iterable[int] = (),
        trust: Trust | None = None,
        mode: Mode = Mode.LOCKSTEP,
        **kwargs: Any,
    ) -> None:
        super().__init__(COORDINATOR_NODE, **kwargs)
        self.config = config
        self.signatures = Signatures(self, trust, mode is Mode.LOCKSTEP, config.model.step_s)
        rules = coordinator.model.platooning
        self.declare_parameter(
            "max_size", rules.max_size, describe("vehicles per platoon", read_only=True)
        )
        self.declare_parameter(
            "catchup_speed_factor",
            rules.catchup_speed_factor,
            describe("joiner speed cap / v_f", read_only=True),
        )
        self.declare_parameter(
            "catchup_max_s",
            rules.catchup_max_s,
            describe("time a joiner has to join, s", read_only=True),
        )
        self.coordinator = coordinator
        self._command_pubs: dict[int, Any] = {}
        self._last_step: int | None = None
        self._status_pub = self.create_publisher(PlatoonStatus, STATUS.topic, STATUS.profile())
        self._step_pub = self.create_publisher(
            FormationStepMsg, FORMATION_STEP.topic, FORMATION_STEP.profile()
        )
        self.create_subscription(
            WorldState, WORLD_STATE.topic, self._on_world, WORLD_STATE.profile()
        )
        for vid in planned_cav_ids:  # made up front, so a recorder subscribes before the run
            self._command_pub(vid)
            self.create_subscription(
                VehicleParamsMsg,
                VEHICLE_PARAMS.topic_for(vid),
                lambda msg, vid=vid: self._on_params(vid, msg),
                VEHICLE_PARAMS.profile(),
            )

    def _on_params(self, vid: int, msg: Any) -> None:
        """A CAV node's announced parameters: its join rule uses its own time gap."""
        if self.signatures.refused(
            msg,
            MessageKind.VEHICLE_PARAMS,
            vehicle_principal(vid),
            VEHICLE_PARAMS.topic_for(vid),
            latched=True,
        ):
            return
        got = announced_overrides(self, msg, self.config)
        if got is not None and got[0] == vid:
            self.coordinator.set_overrides(*got)

    def _command_pub(self, vid: int) -> Any:
        pub = self._command_pubs.get(vid)
        if pub is None:
            pub = self.create_publisher(PlatoonCommand, COMMAND.topic_for(vid), COMMAND.profile())
            self._command_pubs[vid] = pub
        return pub

    def _on_world(self, msg: WorldState) -> None:
        if self._last_step is not None and msg.step <= self._last_step:
            return  # history a transient-local publisher delivered again: decided already
        if self.signatures.refused(msg, MessageKind.WORLD_STATE, WORLD, WORLD_STATE.topic):
            return
        try:
            world = WORLD_STATE.from_msg(msg)
        except InvalidMessageError as exc:
            self.get_logger().error(f"ignored a bad world state: {exc}")
            return
        self.signatures.clock_s = max(self.signatures.clock_s, world.stamp_s)
        commands, statuses = self.coordinator.decide(world)
        for command in commands:  # transient local: a CAV that matches late still gets them
            self._command_pub(command.vehicle_id).publish(
                self.signatures.sign(COMMAND.to_msg(command), MessageKind.COMMAND, command.stamp_s)
            )
        for status in statuses:
            self._status_pub.publish(STATUS.to_msg(status))
        latest = {c.vehicle_id: c.seq for c in commands}
        step = FORMATION_STEP.to_msg(
            FormationStep(
                step=world.step,
                stamp_s=world.stamp_s,
                vehicle_ids=tuple(latest),
                command_seqs=tuple(latest.values()),
            )
        )
        self._step_pub.publish(
            self.signatures.sign(step, MessageKind.FORMATION_STEP, world.stamp_s)
        )
        self._last_step = world.step
        on_road = set(world.vehicle_id.tolist())
        for vid in [v for v in self._command_pubs if v in self.coordinator.command_seq]:
            if vid not in on_road:  # it has left the road: no more commands for it
                self.destroy_publisher(self._command_pubs.pop(vid))


@usage_errors
def main(argv: list[str] | None = None) -> int:
    """`platoon coordinator`: the platoon-formation node."""
    ensure_loopback()
    ros_argv = ["platoon-coordinator", *(argv or [])]
    parser = ArgumentParser(
        prog="platoon coordinator", description=(__doc__ or "").splitlines()[0]
    )
    parser.add_argument("--scenario", required=True)
    parser.add_argument("--mode", choices=[m.value for m in Mode], default=Mode.LOCKSTEP.value)
    parser.add_argument(
        "--keys", help="the run's key directory (`platoon keys`): sign and verify (default: off)"
    )
    args = parser.parse_args(ros_arguments(ros_argv)[1:])
    config = load_config(args.scenario)
    trust = Trust.load(args.keys, COORDINATOR, config.v2x.security)
    rclpy.init(args=ros_argv)
    node = CoordinatorNode(
        Coordinator.for_config(config),
        config,
        planned_cav_ids(config),
        trust,
        Mode(args.mode),
        parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)],
    )
    return run_nodes([node])
