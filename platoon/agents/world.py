"""The world's referee, as its node runs it: ground truth out, each CAV's sensing out, the CAVs'
reported states refereed (plausibility), dead-reckoned in real time, and the rest of the step.

MOBIL lane changing (`Simulation.begin_step`) is the world's tactical layer for every vehicle,
CAVs included: a CAV learns its lane from its sensing (as from its localisation) and the speed
cap of a vehicle seeking a gap to its exit with it, and the coordinator sees the lane change in
the next snapshot. Built from the engine's step view, so the world node, the embedded
recording and tests share one definition.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from platoon.behaviour.guard import FAR_SPACING_M
from platoon.engine.booking import ReportedState
from platoon.engine.simulation import Simulation
from platoon.model.dynamics import max_accel_mps2, min_accel_mps2
from platoon.model.params import Model
from platoon.road.traffic import Neighbours
from platoon.types import Beacon, EventKind, LinkMode, Sensing, VehicleClass, WorldSnapshot

FLEET_WAIT_S = 120.0
"""Wall time a world waits by default for its CAV nodes before the run (a node started by hand,
on another machine or under a debugger has this long to appear); the launcher adds to it for
a large fleet (`tools.run.startup_timeout_s`)."""


def snapshot(sim: Simulation) -> WorldSnapshot:
    """Ground truth of every vehicle at the start of the step, in the engine's (lane,
    position) order."""
    vehicles = sim.vehicles
    return WorldSnapshot(
        step=sim.step_index,
        stamp_s=sim.time_s,
        collisions=sim.collisions,
        vehicle_id=vehicles["vehicle_id"],
        vehicle_class=vehicles["vehicle_class"],
        lane=vehicles["lane"],
        position_m=vehicles["position_m"],
        speed_mps=vehicles["speed_mps"],
        accel_mps2=vehicles["accel_mps2"],
        length_m=vehicles["length_m"],
        platoon_id=vehicles["platoon_id"],
        role=vehicles["role"],
        fuel_rate_lps=vehicles["fuel_rate_lps"],
        link_mode=vehicles["link_mode"],
    )


def sensings(
    sim: Simulation,
    view: Neighbours,
    command_seq: Mapping[int, int],
    fallback: frozenset[int] = frozenset(),
) -> list[Sensing]:
    """The sensing of every CAV on the road for this step (in the snapshot's order): its radar
    reading (`platoon.comms.radar`, the seeded noise the engine draws too), whether the vehicle
    ahead is connected, its localisation; `fallback`: the CAVs the platform's watchdog drives."""
    vehicles = sim.vehicles
    ids, cls = vehicles["vehicle_id"], vehicles["vehicle_class"]
    spacing, ahead_v = sim.config.v2x.radar.reading(
        sim.config.seed, ids, sim.step_index, view.spacing_m, view.ahead_speed_mps
    )
    connected = sim.connected_ahead(view)
    ahead, hold, cap, lane = (
        view.leader,
        view.hold_speed_mps,
        vehicles["seek_cap_mps"],
        vehicles["lane"],
    )
    wall = (ahead < 0) & (view.spacing_m < FAR_SPACING_M)  # an acceleration lane's end
    valid = (ahead >= 0) | wall
    gap = np.where(wall, spacing, view.gap_m + (spacing - view.spacing_m))
    out = []
    for i in np.flatnonzero(cls == VehicleClass.CAV).tolist():
        vid = int(ids[i])
        held = hold is not None and bool(np.isfinite(hold[i]))
        seen = bool(valid[i])
        out.append(
            Sensing(
                vehicle_id=vid,
                valid=seen,
                ahead_id=int(ids[ahead[i]]) if ahead[i] >= 0 else 0,
                gap_m=float(gap[i]) if seen else 0.0,
                spacing_m=float(spacing[i]) if seen else 0.0,
                ahead_speed_mps=float(ahead_v[i]) if seen else 0.0,
                ahead_accel_mps2=float(view.ahead_accel_mps2[i]) if seen else 0.0,
                stamp_s=sim.time_s,
                step=sim.step_index,
                own_position_m=float(vehicles["position_m"][i]),
                own_speed_mps=float(vehicles["speed_mps"][i]),
                hold=held,
                hold_speed_mps=float(hold[i]) if held and hold is not None else 0.0,
                command_seq=command_seq.get(vid, 0),
                own_lane=int(lane[i]),
                speed_cap_mps=float(cap[i]),
                ahead_connected=bool(connected[i]),
                fallback=vid in fallback,
            )
        )
    return out


def finish(
    sim: Simulation,
    view: Neighbours,
    reported: Mapping[int, ReportedState],
    plant: bool = False,
) -> None:
    """The world's end of a step: plan every vehicle (the reported ones are overwritten by
    what their CAVs report or, with `plant`, moved by their commands), move everyone."""
    sim.finish_step(view, sim.plan(view), reported, plant)


def step_events(
    sim: Simulation, before: WorldSnapshot, collisions_before: int, changes_before: int
) -> list[tuple[EventKind, int, str]]:
    """What the world records of the step just finished: exits, new contacts, and the CAVs'
    link-mode changes (a degradation, a recovery, a safe stop, the watchdog, a hand-back)."""
    on_road = set(sim.vehicles["vehicle_id"].tolist())
    events = [(EventKind.EXIT, v, "left the road") for v in before.vehicle_id.tolist()]
    events = [e for e in events if e[1] not in on_road]
    if sim.collisions > collisions_before:
        contacts = f"{sim.collisions - collisions_before} new contact(s)"
        events.append((EventKind.COLLISION, 0, contacts))
    for change in sim.link_changes[changes_before:]:
        detail = (
            change.detail or f"link {change.before.name.lower()} -> {change.after.name.lower()}"
        )
        if change.before is LinkMode.FALLBACK:
            events.append((EventKind.HANDBACK, change.vehicle_id, "continues the fallback state"))
        else:
            events.append((EventKind[change.after.name], change.vehicle_id, detail))
    return events


def embedded_step(sim: Simulation, view: Neighbours) -> None:
    """The rest of an embedded step after `begin_step`: formation, planning, motion."""
    sim.form_platoons(view)
    finish(sim, view, {})


def implausible(
    position_m: float,
    speed_mps: float,
    reported_position_m: float,
    reported_speed_mps: float,
    model: Model,
) -> str | None:
    """Why a CAV's reported end-of-step state cannot follow from its state a step earlier under
    the vehicle's own bounds (eqs 5, 6, 9), or None: the world referees the physics of CAVs."""
    dt, tol = model.step_s, 1e-6
    a_max = float(max_accel_mps2(speed_mps, model.vehicle, model.road))
    a_min = min_accel_mps2(model.vehicle, model.road)
    v_lo, v_hi = max(speed_mps + a_min * dt, 0.0), speed_mps + a_max * dt
    if not v_lo - tol <= reported_speed_mps <= v_hi + tol:
        return f"speed {reported_speed_mps:.3f} m/s outside [{v_lo:.3f}, {v_hi:.3f}]"
    moved = reported_position_m - position_m
    if not -tol <= moved <= speed_mps * dt + 0.5 * a_max * dt * dt + tol:
        return f"moved {moved:.3f} m in one step from {speed_mps:.3f} m/s"
    return None


def dead_reckon(beacon: Beacon, at_s: float) -> ReportedState:
    """A CAV's state at `at_s` from its latest beacon, at constant acceleration (never
    reversing): real time only, where beacons and world ticks are not aligned."""
    ahead_s = max(at_s - beacon.stamp_s, 0.0)
    v, a = beacon.speed_mps, beacon.accel_mps2
    if a < 0.0 and v + a * ahead_s < 0.0:
        x, v_end = beacon.position_m + v * v / (-2.0 * a), 0.0
    else:
        x, v_end = beacon.position_m + v * ahead_s + 0.5 * a * ahead_s**2, v + a * ahead_s
    return ReportedState(x, v_end, a, beacon.role, beacon.platoon_id, beacon.link_mode)
