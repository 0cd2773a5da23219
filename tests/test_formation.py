"""The join rule's options (issue 11): the paper's rule, the reach check and the retry wait, the
join books every run keeps, and platoons across link ends.

The paper (p. 9): a CAV catches up at +7 % for at most 6.5 s, else it leads a new platoon;
nothing more. `join_reach_check` and `join_retry_s` are the project's additions, named options.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
from runtime_helpers import ROOT

from platoon.behaviour.formation import FormationState, join_reach_m, update_formation
from platoon.behaviour.guard import FAR_SPACING_M
from platoon.engine import LanePolicy, PlatoonPolicy, SimConfig, Simulation
from platoon.engine.booking import JoinBooks
from platoon.model.params import Model, Platooning
from platoon.road.corridor import Corridor, OdFlow
from platoon.scenario import load
from platoon.types import Role, controlled_mask

PAPER = Platooning(join_reach_check=False, join_retry_s=math.inf)
#: the project's earlier rule, now named options
CHECKED = Platooning(join_reach_check=True, join_retry_s=6.5)
SPEED_MPS = 25.0


def desired_spacing_m(model: Model) -> float:
    return model.road.jam_spacing_m + model.controller.time_gap_s * SPEED_MPS


def pair(role: Role, pid: int, *, join_since_s: float = 0.0, retry_at_s: float = 0.0) -> Any:
    """A platoon leader and, behind it, one CAV in the given role."""
    return FormationState(
        role=np.array([Role.LEADER, role], np.int64),
        platoon_id=np.array([1, pid], np.int64),
        join_since_s=np.array([0.0, join_since_s]),
        retry_at_s=np.array([0.0, retry_at_s]),
        next_platoon_id=3,
    )


def step(state: FormationState, model: Model, spacing_m: float, now_s: float) -> None:
    update_formation(
        state,
        now_s,
        np.ones(2, bool),
        np.array([-1, 0], np.int64),
        np.array([FAR_SPACING_M, spacing_m]),
        np.full(2, SPEED_MPS),
        np.full(2, SPEED_MPS),
        model,
    )


def test_the_reach_check_keeps_a_far_cav_out_and_the_paper_rule_lets_it_try() -> None:
    checked = replace(Model(), platooning=CHECKED)
    far_m = desired_spacing_m(checked) + 60.0  # in join range (150 m), beyond a 6.5 s catch-up
    reach = join_reach_m(np.array([SPEED_MPS]), np.array([SPEED_MPS]), checked)[0]
    assert 60.0 > reach > 0.0
    state = pair(Role.NONE, 0)
    step(state, checked, far_m, 100.0)
    assert state.role[1] == Role.LEADER and state.platoon_id[1] != 1  # leads its own
    paper = Model()  # the default: the paper's rule
    assert paper.platooning == PAPER
    state = pair(Role.NONE, 0)
    step(state, paper, far_m, 100.0)
    assert state.role[1] == Role.JOINING and state.platoon_id[1] == 1  # catches up


def test_a_timed_out_joiner_leads_and_waits_join_retry_s_before_it_tries_again() -> None:
    for retry_s in (math.inf, 6.5):  # the paper's "else it leads"; the earlier wait
        model = replace(Model(), platooning=replace(PAPER, join_retry_s=retry_s))
        far_m = desired_spacing_m(model) + 60.0
        state = pair(Role.JOINING, 1, join_since_s=100.0)
        step(state, model, far_m, 106.6)  # 6.6 s > catchup_max_s: the paper's time-out
        assert state.role[1] == Role.LEADER and state.platoon_id[1] != 1
        assert state.retry_at_s[1] == 106.6 + retry_s
        step(state, model, far_m, 110.0)
        assert state.role[1] == Role.LEADER  # waiting
        step(state, model, far_m, 113.2)
        assert (state.role[1] == Role.JOINING) == (retry_s == 6.5)  # tries again, or leads on


def test_the_join_books_count_transitions_and_follower_time() -> None:
    none, lead, follow, join = (int(r) for r in Role)
    books = JoinBooks()
    cav = np.ones(3, bool)
    books = books.booked(np.array([none, none, none]), np.array([lead, join, join]), cav, 0.1)
    books = books.booked(np.array([lead, join, join]), np.array([lead, follow, join]), cav, 0.1)
    books = books.booked(np.array([lead, follow, join]), np.array([lead, follow, lead]), cav, 0.1)
    assert (books.attempts, books.joined) == (2, 1)
    assert books.follower_s == 0.2 and abs(books.cav_s - 0.9) < 1e-12
    assert abs(books.follower_share - 0.2 / 0.9) < 1e-12


def test_a_corridor_run_books_its_joins_under_either_rule() -> None:
    config = replace(load(ROOT / "scenarios" / "corridor_quick.yaml"), duration_s=200.0)
    paper = Simulation(config).run().joins
    checked_model = replace(config.model, platooning=replace(config.model.platooning, **{
        "join_reach_check": True, "join_retry_s": 6.5}))  # fmt: skip
    today = Simulation(replace(config, model=checked_model)).run().joins
    for books in (today, paper):
        assert books.attempts >= books.joined > 0
        assert 0.0 < books.follower_s < books.cav_s
    assert paper != today  # the options change the run


def three_at_a_cut(head: Any = None) -> Any:
    """A platoon of three (leader, two followers), the middle one just behind a link end."""
    return FormationState(
        role=np.array([Role.LEADER, Role.FOLLOWER, Role.FOLLOWER], np.int64),
        platoon_id=np.array([1, 1, 1], np.int64),
        join_since_s=np.zeros(3),
        retry_at_s=np.zeros(3),
        next_platoon_id=2,
        link_head=head,
    )


def form(
    state: FormationState, cut: list[bool], now_s: float = 10.0, cav: tuple[bool, ...] = (1, 1, 1)
) -> None:
    spacing = desired_spacing_m(Model())
    ahead = np.where(cut, -1, np.arange(3) - 1)
    update_formation(
        state,
        now_s,
        np.array(cav),
        ahead,
        np.where(ahead >= 0, spacing, FAR_SPACING_M),
        np.full(3, SPEED_MPS),
        np.full(3, SPEED_MPS),
        Model(),
        cut=np.array(cut),
    )


def test_the_vehicle_behind_a_link_end_heads_a_new_platoon_and_keeps_the_controller() -> None:
    state = three_at_a_cut()
    form(state, [False, True, False])  # the leader has passed the link end
    assert state.role.tolist() == [Role.LEADER, Role.LEADER, Role.FOLLOWER]
    assert state.platoon_id[1] == state.platoon_id[2] != 1
    assert state.link_head is not None and state.link_head.tolist() == [False, True, False]
    assert controlled_mask(state.role, state.link_head).tolist() == [False, True, True]
    # It passes the link end too: leading alone behind the first, it joins it again; the one
    # behind it, now cut, heads the rest.
    form(state, [False, False, True], 10.1)
    assert state.role.tolist() == [Role.LEADER, Role.JOINING, Role.LEADER]
    assert state.link_head.tolist() == [False, False, True]
    # A head whose vehicle ahead is no CAV of a platoon (a human cut in) leads by the RPA again.
    state.role[1], state.platoon_id[1] = Role.NONE, 0
    form(state, [False, False, False], 10.2, cav=(True, False, True))
    assert state.role[2] == Role.LEADER and not state.link_head[2]


def test_a_per_link_platoon_crosses_link_ends_as_a_connected_one_does() -> None:
    """Issue 11 point 2: before, the vehicle behind each cut fell back to the road's model
    (at a platoon's spacing it wants about 50 km/h), coasted and caught up again: 0.34 % more
    fuel per trip than connected platoons on this road, and a lower least speed."""
    out = {}
    for per_link in (False, True):
        config = SimConfig(
            corridor=Corridor((500.0,) * 6, lanes=1),
            od=(OdFlow("start", "end", 1500.0),),
            cav_share=1.0,
            duration_s=400.0,
            policy=PlatoonPolicy(LanePolicy.ALL, 22, per_link),
            seed=2,
            record_trajectories=True,
        )
        sim = Simulation(config)
        result = sim.run()
        traj = result.trajectories
        out[per_link] = (result.trips["fuel_l"].mean(), traj["speed_mps"].min(), result)
    (fuel_c, low_c, _), (fuel_p, low_p, per_link_run) = out[False], out[True]
    assert per_link_run.collisions == 0 and len(per_link_run.trips) > 100
    assert abs(fuel_p / fuel_c - 1.0) < 5e-4
    assert low_p >= low_c - 0.1
