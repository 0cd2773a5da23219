"""The join rule's options (issue 11): the paper's rule, the reach check and the retry wait, and
the join books every run keeps.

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
from platoon.engine import Simulation
from platoon.engine.booking import JoinBooks
from platoon.model.params import Model, Platooning
from platoon.scenario import load
from platoon.types import Role

PAPER = Platooning(join_reach_check=False, join_retry_s=math.inf)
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
    checked = Model()  # today's default: the reach check on
    far_m = desired_spacing_m(checked) + 60.0  # in join range (150 m), beyond a 6.5 s catch-up
    reach = join_reach_m(np.array([SPEED_MPS]), np.array([SPEED_MPS]), checked)[0]
    assert 60.0 > reach > 0.0
    state = pair(Role.NONE, 0)
    step(state, checked, far_m, 100.0)
    assert state.role[1] == Role.LEADER and state.platoon_id[1] != 1  # leads its own
    paper = replace(checked, platooning=PAPER)
    state = pair(Role.NONE, 0)
    step(state, paper, far_m, 100.0)
    assert state.role[1] == Role.JOINING and state.platoon_id[1] == 1  # catches up


def test_a_timed_out_joiner_leads_and_waits_join_retry_s_before_it_tries_again() -> None:
    for retry_s in (math.inf, 6.5):  # the paper's "else it leads"; today's wait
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
    today = Simulation(config).run().joins
    paper_model = replace(config.model, platooning=replace(config.model.platooning, **{
        "join_reach_check": False, "join_retry_s": math.inf}))  # fmt: skip
    paper = Simulation(replace(config, model=paper_model)).run().joins
    for books in (today, paper):
        assert books.attempts >= books.joined > 0
        assert 0.0 < books.follower_s < books.cav_s
    assert paper != today  # the options change the run
