"""Coordinator node: dynamic platoon formation for the whole road, lane by lane.

On every /world/state it applies the formation rules (`platoon.coordination.Coordinator`, the
same rules as the embedded engine), sends each CAV whose role, platoon or place changed a command
on /vehicle_<id>/command, publishes the changed platoons on /platoon/status, and answers the world
with /platoon/formation_step (the lockstep barrier: which vehicles got which command).
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from typing import Any

import rclpy
from platoon_msgs.msg import FormationStep as FormationStepMsg  # type: ignore[attr-defined]
from platoon_msgs.msg import PlatoonCommand, PlatoonStatus, WorldState  # type: ignore[attr-defined]
from rclpy.node import Node
from rclpy.parameter import Parameter

from nodes.common import describe, ensure_loopback, load_config, run_nodes
from platoon.coordination import Coordinator
from platoon.types import FormationStep
from platoon.world import planned_cav_ids
from platoon_msgs_py import topics
from platoon_msgs_py.convert import (
    InvalidMessageError,
    command_to_msg,
    formation_step_to_msg,
    status_to_msg,
    world_from_msg,
)
from platoon_msgs_py.qos import COMMAND_QOS, FORMATION_STEP_QOS, STATUS_QOS, WORLD_STATE_QOS


class CoordinatorNode(Node):
    """A thin shell around `Coordinator`."""

    def __init__(
        self, coordinator: Coordinator, planned_cav_ids: Iterable[int] = (), **kwargs: Any
    ) -> None:
        super().__init__("coordinator", **kwargs)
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
        self._status_pub = self.create_publisher(
            PlatoonStatus, topics.PLATOON_STATUS_TOPIC, STATUS_QOS
        )
        self._step_pub = self.create_publisher(
            FormationStepMsg, topics.FORMATION_STEP_TOPIC, FORMATION_STEP_QOS
        )
        self.create_subscription(
            WorldState, topics.WORLD_STATE_TOPIC, self._on_world, WORLD_STATE_QOS
        )
        for vid in planned_cav_ids:  # made up front, so a recorder subscribes before the run
            self._command_pub(vid)

    def _command_pub(self, vid: int) -> Any:
        pub = self._command_pubs.get(vid)
        if pub is None:
            pub = self.create_publisher(PlatoonCommand, topics.command_topic(vid), COMMAND_QOS)
            self._command_pubs[vid] = pub
        return pub

    def _on_world(self, msg: WorldState) -> None:
        if self._last_step is not None and msg.step <= self._last_step:
            return  # history a transient-local publisher delivered again: decided already
        try:
            world = world_from_msg(msg)
        except InvalidMessageError as exc:
            self.get_logger().error(f"ignored a bad world state: {exc}")
            return
        commands, statuses = self.coordinator.decide(world)
        for command in commands:  # transient local: a CAV that matches late still gets them
            self._command_pub(command.vehicle_id).publish(command_to_msg(command))
        for status in statuses:
            self._status_pub.publish(status_to_msg(status))
        latest = {c.vehicle_id: c.seq for c in commands}
        step = formation_step_to_msg(
            FormationStep(
                step=world.step,
                stamp_s=world.stamp_s,
                vehicle_ids=tuple(latest),
                command_seqs=tuple(latest.values()),
            )
        )
        self._step_pub.publish(step)
        self._last_step = world.step
        on_road = set(world.vehicle_id.tolist())
        for vid in [v for v in self._command_pubs if v in self.coordinator.command_seq]:
            if vid not in on_road:  # it has left the road: no more commands for it
                self.destroy_publisher(self._command_pubs.pop(vid))


def main(argv: list[str] | None = None) -> int:
    """`platoon coordinator`: the platoon-formation node."""
    ensure_loopback()
    ros_argv = ["platoon-coordinator", *(argv or [])]
    parser = argparse.ArgumentParser(
        prog="platoon coordinator", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--scenario", required=True)
    args = parser.parse_args(rclpy.utilities.remove_ros_args(ros_argv)[1:])
    config = load_config(args.scenario)
    rclpy.init(args=ros_argv)
    node = CoordinatorNode(
        Coordinator.for_config(config),
        planned_cav_ids(config),
        parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)],
    )
    return run_nodes([node])
