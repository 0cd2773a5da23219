"""Misbehaviour detection on board (`CavAgent`) and end to end (the lockstep protocol of world,
coordinator and agents, no ROS): an equivocation keeps the first beacon; a CAV behind a liar
distrusts it, drives radar-only, beacons whom it distrusts and trusts it again after distrust_s;
a real-time CAV judges its radio's newest beacon. Honest lossy runs raise nothing and match the
engine bit for bit; every CAV lying is caught; with detection off the cap alone keeps a perfect
radar's CAVs from colliding; a lie within the tolerance goes unseen and costs little.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import replace

from test_misbehaviour import DT, MODEL, SENDER, beacon

from platoon.agents.cav import CavAgent
from platoon.agents.coordinator import Coordinator
from platoon.agents.world import finish, sensings, snapshot
from platoon.behaviour.misbehaviour import Plausibility
from platoon.comms.channel import Channel
from platoon.comms.radar import Radar
from platoon.engine import Demand, Incident, ReportedState, SimConfig, Simulation, V2x, single_lane
from platoon.types import Beacon, LinkMode, Sensing, VehicleClass

# ---- 1. a CAV agent -----------------------------------------------------------------------------


def sensing(
    step: int, own: tuple[float, float], ahead: tuple[float, float], **kw: object
) -> Sensing:
    return Sensing(
        vehicle_id=2, valid=True, ahead_id=SENDER, gap_m=ahead[0] - own[0] - 4.88,
        spacing_m=ahead[0] - own[0], ahead_speed_mps=ahead[1], ahead_accel_mps2=0.0,
        stamp_s=step * DT, step=step, own_position_m=own[0], own_speed_mps=own[1],
        ahead_connected=True, **kw,  # type: ignore[arg-type]
    )  # fmt: skip


def test_an_agent_keeps_the_first_of_two_beacons_for_one_step_and_distrusts_the_sender() -> None:
    agent = CavAgent.create(2, MODEL)
    first, second = beacon(130.0, 25.0, 4), beacon(140.0, 25.0, 4)
    agent.receive(first)
    agent.receive(first)  # the same again (a re-sent step): fine
    assert agent.detections == []
    agent.receive(second)
    assert agent.held[SENDER][4] == first
    assert agent.detections == [(SENDER, 4, "equivocation")]


def test_an_agent_drives_on_radar_behind_a_liar_and_beacons_it() -> None:
    """Lockstep, one CAV behind a connected vehicle at 25 m/s, 30 m ahead; from step 20 the
    vehicle ahead claims to be 6 m further on: the CAV distrusts it at once, degrades to
    radar-only, says whom it distrusts, and trusts it again distrust_s + recover_s later."""
    agent = CavAgent.create(2, MODEL, V2x(plausibility=Plausibility(distrust_s=2.0)))
    own, ahead, modes, said = (100.0, 25.0), (130.0, 25.0), [], []
    for k in range(80):
        x_ahead = ahead[0] + 25.0 * DT * k
        lie = 6.0 if 20 <= k < 25 else 0.0
        agent.receive(beacon(x_ahead + lie, 25.0, k))
        s = sensing(
            k,
            (agent.position_m if k else own[0], agent.speed_mps if k else own[1]),
            (x_ahead, 25.0),
        )
        out = agent.step(s)
        modes.append(agent.link_mode)
        said.append(out.distrusted_id)
    assert agent.detections == [(SENDER, 20, "continuity")]  # a 6 m jump; the radar agrees
    assert modes[:20] == [LinkMode.COOPERATIVE] * 20
    assert set(modes[20:44]) == {LinkMode.RADAR}  # 24 + 20 steps of distrust: to step 44
    assert said[19] == 0 and said[20] == said[43] == SENDER and said[44] == 0
    assert modes[-1] is LinkMode.COOPERATIVE  # 1 s of fresh, trusted beacons after step 45


def test_a_real_time_agent_judges_the_newest_beacon_against_its_sensing() -> None:
    agent = CavAgent.create(2, MODEL)
    for k in range(40):
        now = k * DT + 0.013
        x_ahead = 130.0 + 25.0 * k * DT
        b = beacon(
            x_ahead + 25.0 * 0.05 + (8.0 if k >= 30 else 0.0), 25.0, k, stamp_s=k * DT + 0.05
        )
        s = sensing(k, (agent.position_m or 100.0, agent.speed_mps or 25.0), (x_ahead, 25.0))
        agent.step(
            s,
            spacing_m=s.own_position_m + s.spacing_m - (agent.position_m or 100.0),
            now_s=now,
            v2v=b,
        )
        if k < 30:
            assert agent.detections == [], k
    assert agent.detections and agent.detections[0][0] == SENDER and agent.distrusted_id == SENDER


# ---- 2. end to end: the lockstep protocol with liars --------------------------------------------


def run_with_liars(
    config: SimConfig, liars: Callable[[int], bool], lie: Callable[[Beacon], Beacon]
) -> tuple[Simulation, dict[int, CavAgent]]:
    """World + coordinator + one agent per CAV in lockstep (`test_distributed_logic`'s loop):
    a liar reports its true state to the world (the physics) and `lie(beacon)` to the others."""
    sim = Simulation(config)
    coordinator = Coordinator.for_config(config)
    agents: dict[int, CavAgent] = {}
    recent: deque[Beacon] = deque(maxlen=2000)
    while not sim.done:
        view = sim.begin_step()
        snap = snapshot(sim)
        snap.stamp_s = round(snap.stamp_s * 1e9) / 1e9
        commands, _ = coordinator.decide(snap)
        for vid in snap.vehicle_id[snap.vehicle_class == VehicleClass.CAV].tolist():
            if vid not in agents:
                model = config.model_of(vid, VehicleClass.CAV)
                agents[vid] = CavAgent.create(vid, model, config.v2x, config.seed)
                for b in recent:
                    agents[vid].receive(b)
        for command in commands:
            agents[command.vehicle_id].apply(command)
        reported, beacons = {}, []
        for s in sensings(sim, view, coordinator.command_seq):
            agent = agents[s.vehicle_id]
            assert agent.ready_for(s)
            b = agent.step(s)
            reported[s.vehicle_id] = ReportedState(
                b.position_m, b.speed_mps, b.accel_mps2, b.role, b.platoon_id, b.link_mode
            )
            beacons.append(lie(b) if liars(b.vehicle_id) else b)
        finish(sim, view, reported)
        for b in beacons:
            for agent in agents.values():
                agent.receive(b)
        recent.extend(beacons)
    return sim, agents


def braking_road(v2x: V2x, duration_s: float = 70.0) -> SimConfig:
    """CAVs only, an emergency stop at 35 s (brake to 0 at 600 m for 20 s)."""
    return single_lane(
        road_length_m=1200.0,
        duration_s=duration_s,
        demand=Demand(flow_vph=2400.0, cav_share=1.0),
        incidents=(Incident(35.0, 20.0, 0.0, 600.0),),
        record_trajectories=True,
        v2x=v2x,
    )


def more_room(b: Beacon) -> Beacon:
    """The dangerous lie: 8 m further on and 3 m/s faster than it is (more room to close up)."""
    return replace(b, position_m=b.position_m + 8.0, speed_mps=b.speed_mps + 3.0)


def test_an_honest_lossy_run_raises_nothing_and_matches_the_engine() -> None:
    config = replace(
        braking_road(
            V2x(
                Channel(rate_hz=5.0, latency_s=0.1, jitter_s=0.2, loss=0.3, burst_enter=0.05),
                Radar(gap_noise_m=0.5, speed_noise_mps=0.2),
            )
        ),
        cav_share=0.8,
    )
    embedded = Simulation(config).run()
    sim, agents = run_with_liars(config, lambda vid: False, more_room)
    assert all(a.detections == [] for a in agents.values())
    assert embedded.trajectories.tobytes() == sim.result().trajectories.tobytes()
    assert embedded.collisions == 0


def further_on(b: Beacon) -> Beacon:
    """A consistent lie: 8 m further on than it is (each beacon continues the last)."""
    return replace(b, position_m=b.position_m + 8.0)


def test_every_cav_lying_is_caught_and_nobody_collides() -> None:
    sim, agents = run_with_liars(braking_road(V2x()), lambda vid: True, further_on)
    result = sim.result()
    assert result.collisions == 0 and result.min_gap_m > 0.0
    caught = [a for a in agents.values() if a.detections]
    assert len(caught) > 10
    # 8 m off the radar (a lie heard before the radar saw the sender is accepted, then the next
    # one is compared with the radar: it continues the first, so only the radar can tell)
    assert {why for a in caught for _, _, why in a.detections} == {"radar_position"}
    assert sum(a.link_mode is LinkMode.RADAR for a in caught) > 10


def test_an_undetected_lie_is_harmless_with_a_perfect_radar() -> None:
    """Detection off: every CAV's lie reaches its follower's controller, capped by the radar;
    the emergency stop ends without contact, as in the honest run."""
    off = V2x(plausibility=Plausibility(enabled=False))
    sim, agents = run_with_liars(braking_road(off), lambda vid: True, more_room)
    result = sim.result()
    assert all(a.detections == [] for a in agents.values())
    assert result.collisions == 0 and result.min_gap_m > 0.0


def test_a_lie_within_the_tolerance_goes_unseen_and_gains_at_most_its_size() -> None:
    """The residual: with radar noise (0.5 m, 0.2 m/s) a lie of the tolerance (0.1 m further
    on, 0.1 m/s faster) is within every check; the emergency stop still ends without contact,
    the bumper gap at most a little below the honest run's 0.68 m."""
    noisy = V2x(radar=Radar(gap_noise_m=0.5, speed_noise_mps=0.2))
    tol = Plausibility()
    assert (tol.radar_position_tolerance_m, tol.radar_speed_tolerance_mps) == (0.1, 0.1)

    def inside(b: Beacon) -> Beacon:
        return replace(b, position_m=b.position_m + 0.1, speed_mps=b.speed_mps + 0.1)

    sim, agents = run_with_liars(
        replace(braking_road(noisy), record_trajectories=False), lambda vid: True, inside
    )
    result = sim.result()
    assert all(a.detections == [] for a in agents.values())
    assert result.collisions == 0 and result.min_gap_m > 0.4
