"""The world's start-up gate: before the first step, wait (bounded) until the coordinator and
every planned CAV node are up and the run's recorder listens to all their topics."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from rclpy.executors import Executor

from nodes.common import spin_until
from platoon_msgs_py import channels
from platoon_msgs_py.channels import BEACONS, COMMAND, FORMATION_STEP, SENSING, WORLD_STATE
from tools.isolation import COORDINATOR_NODE, RECORDER_NODE

if TYPE_CHECKING:
    from nodes.world import WorldNode

MATCH_SETTLE_S = 1.0
"""Wall time the world waits once the recorder subscribes to every topic, before the first step:
a subscription is in the graph before it is matched to the CAV's writer, and the world cannot
see that match. A CI run's recorder matched vehicle 1's beacons about 0.7 s late and, the history
being 64 deep, lost its first 9 beacons."""


def wait_for_fleet(
    world: WorldNode, executor: Executor, timeout_s: float, recorder: bool
) -> float | None:
    """Wall seconds until everyone was up, or None (logged) after `timeout_s`; a node started
    by hand, on another machine or under a debugger, has this long to appear."""
    missing = sorted(world.expected_cavs)
    world.get_logger().info(f"waiting up to {timeout_s:g} s for {len(missing)} CAV nodes")
    for vid in missing:
        world.sensing_pub(vid)

    def recorded(topic: str) -> bool:  # the run's recorder (if any) listens to it
        if not recorder:
            return True
        subs = world.get_subscriptions_info_by_topic(topic)
        return any(info.node_name == RECORDER_NODE for info in subs)

    def coordinator_up() -> bool:  # it listens to the state and offers its decisions
        listens = world.get_subscriptions_info_by_topic(WORLD_STATE.topic)
        offers = world.get_publishers_info_by_topic(FORMATION_STEP.topic)
        return any(i.node_name == COORDINATOR_NODE for i in listens) and any(
            i.node_name == COORDINATOR_NODE for i in offers
        )

    confirmed: set[int] = set()  # up, and the recorder listens to its topics

    def cav_up(v: int) -> bool:
        if (
            v not in confirmed
            and world.ready(v)
            and all(recorded(c.topic_for(v)) for c in (SENSING, BEACONS, COMMAND))
        ):
            confirmed.add(v)
        return v in confirmed

    def all_up() -> bool:
        world.check_alone(executor)
        return (
            coordinator_up()
            and all(recorded(c.topic) for c in channels.FIXED)
            and all(cav_up(v) for v in missing)
        )

    waited_from = time.monotonic()
    if spin_until(executor, all_up, timeout_s):
        up_s = time.monotonic() - waited_from
        if recorder:  # the graph shows a subscription before it is matched: let the recorder's
            spin_until(executor, lambda: False, MATCH_SETTLE_S)  # matches catch up
        return up_s
    late = [v for v in missing if not world.ready(v)]
    unrecorded = [v for v in missing if v not in late and not cav_up(v)]
    world.get_logger().warning(
        f"CAV nodes not up after {timeout_s:g} s: {late}"
        + (f"; not yet recorded: {len(unrecorded)} CAVs' topics" if unrecorded else "")
        + ("" if coordinator_up() else "; the coordinator is not up either")
    )
    return None
