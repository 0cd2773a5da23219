"""Beacons screened at every receiver: the topic's vehicle, no step from the future, counted."""

from __future__ import annotations

from platoon.agents.screening import MAX_STEPS_AHEAD, BeaconScreen, Refusal
from platoon.comms.channel import V2vCounts
from platoon.types import Beacon, Role


def beacon(vehicle_id: int, step: int) -> Beacon:
    return Beacon(vehicle_id, 0, 10.0, 20.0, 0.0, 4.88, 0, 0, Role.NONE, 1, 0.1 * step, step)


def test_a_beacon_must_come_on_its_own_vehicles_topic() -> None:
    screen = BeaconScreen()
    assert screen.admits(beacon(4, 10), 4, 9)
    assert not screen.admits(beacon(5, 10), 4, 9)
    assert screen.refused == {"wrong_topic": 1}


def test_a_beacon_may_describe_at_most_the_step_after_next() -> None:
    screen = BeaconScreen()
    now = 100
    assert screen.admits(beacon(4, now + MAX_STEPS_AHEAD), 4, now)
    assert not screen.admits(beacon(4, now + MAX_STEPS_AHEAD + 1), 4, now)
    assert not screen.admits(beacon(4, 2**64 - 1), 4, now)
    assert screen.admits(beacon(4, 2**64 - 1), 4, None)  # not stepping yet: nothing to judge
    assert screen.refused == {"future_step": 2}


def test_refusals_add_up_across_receivers() -> None:
    screen = BeaconScreen()
    screen.refuse(Refusal.MALFORMED)
    screen.refuse(Refusal.MALFORMED)
    books, other = V2vCounts(rejected=dict(screen.refused)), V2vCounts(rejected={"malformed": 1})
    books.merge(other)
    assert books.summary(0.1)["rejected"] == {"malformed": 3}
    assert V2vCounts.from_json(books.to_json(7)).rejected == {"malformed": 3}


def test_a_cav_caps_a_commanded_catch_up_speed_itself() -> None:
    """A JOIN asking for 60 m/s (a phantom platoon's bait) is capped at the vehicle's own
    catch-up speed, c v_f (paper p. 9: +7 %)."""
    from platoon.agents.cav import CavAgent
    from platoon.model.params import Model
    from platoon.types import Command, CommandKind

    model = Model()
    agent = CavAgent.create(3, model)
    agent.apply(Command(3, CommandKind.JOIN, 9, 2, 0, 60.0, 6.5, 1, 0.0))
    own = model.platooning.catchup_speed_factor * model.road.free_speed_mps
    assert agent.catchup_speed_mps == own < 60.0
    agent.apply(Command(3, CommandKind.JOIN, 9, 2, 0, 25.0, 6.5, 2, 0.0))
    assert agent.catchup_speed_mps == 25.0  # a slower one is obeyed
