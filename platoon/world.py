"""What the traffic world tells the others, for either engine: ground-truth snapshots and each
CAV's sensing; and the world's share of a distributed step (every vehicle the CAVs do not report).

The world runs the single-lane `Simulation` or the multi-lane `CorridorSimulation`; in a
corridor, MOBIL lane changing (`CorridorSimulation.begin_step`) is the world's tactical layer for
every vehicle, CAVs included: a CAV learns its lane from its sensing (as from its localisation)
and the speed cap of a vehicle seeking a gap to its exit with it, and the coordinator sees the
lane change in the next snapshot. Built from an engine's step view, so the world node, the
embedded recording and tests share one definition.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from platoon.control import FAR_SPACING_M
from platoon.dynamics import max_accel_mps2, min_accel_mps2
from platoon.multilane import CorridorConfig, CorridorSimulation, Neighbours
from platoon.params import Model
from platoon.sim import ReportedState, SimConfig, Simulation, StepView
from platoon.sim import planned_cav_ids as _single_lane_cav_ids
from platoon.types import Sensing, VehicleClass, WorldSnapshot

Engine = Simulation | CorridorSimulation
View = StepView | Neighbours  #: what `begin_step` of an engine returns


def engine(config: SimConfig | CorridorConfig) -> Engine:
    """The engine of a scenario: single-lane or corridor."""
    return CorridorSimulation(config) if isinstance(config, CorridorConfig) else Simulation(config)


def planned_cav_ids(config: SimConfig | CorridorConfig) -> list[int]:
    """Ids of the CAVs the run's demand will bring (ids are 1, 2, ... in arrival order)."""
    if isinstance(config, SimConfig):
        return _single_lane_cav_ids(config)
    classes = CorridorSimulation(config).arrivals.vehicle_class
    return [i + 1 for i in np.flatnonzero(classes == VehicleClass.CAV).tolist()]


def done(sim: Engine) -> bool:
    """The run is over: `duration_s` reached (or, in a corridor, everyone has left)."""
    if sim.step_index >= round(sim.config.duration_s / sim.model.step_s):
        return True
    return isinstance(sim, CorridorSimulation) and sim.finished


def upcoming_cav_ids(sim: Engine) -> list[int]:
    """CAVs that may enter at the coming step (the world waits for their nodes first)."""
    if isinstance(sim, Simulation):
        pending = sim.pending_entry()
        return [pending[0]] if pending is not None and pending[1] == VehicleClass.CAV else []
    classes = sim.arrivals.vehicle_class
    return [vid for vid in sim.queued_ids() if classes[vid - 1] == VehicleClass.CAV]


def snapshot(sim: Engine, view: View) -> WorldSnapshot:
    """Ground truth of every vehicle at the start of the view's step (a corridor's vehicles in
    the engine's (lane, position) order, a single lane's front first)."""
    vehicles = sim.vehicles
    n = vehicles["vehicle_id"].size
    return WorldSnapshot(
        step=sim.step_index,
        stamp_s=sim.time_s,
        collisions=sim.collisions,
        vehicle_id=vehicles["vehicle_id"],
        vehicle_class=vehicles["vehicle_class"],
        lane=vehicles.get("lane", np.zeros(n, np.int64)),
        position_m=vehicles["position_m"],
        speed_mps=vehicles["speed_mps"],
        accel_mps2=vehicles["accel_mps2"],
        length_m=vehicles["length_m"],
        platoon_id=vehicles["platoon_id"].copy(),
        role=vehicles["role"].copy(),
        fuel_rate_lps=np.zeros(n),
    )


def sensings(sim: Engine, view: View, command_seq: Mapping[int, int]) -> list[Sensing]:
    """The sensing of every CAV on the road for this step (in the snapshot's order)."""
    vehicles = sim.vehicles
    ids, cls = vehicles["vehicle_id"], vehicles["vehicle_class"]
    n = ids.size
    hold: np.ndarray | None
    if isinstance(view, StepView):
        ahead, hold, cap = view.ahead, view.hold_speed_mps, np.full(n, np.inf)
        lane = np.zeros(n, np.int64)
        valid = ahead >= 0
        gap = view.gap_m
    else:
        ahead, hold, cap, lane = view.leader, None, vehicles["seek_cap_mps"], vehicles["lane"]
        wall = (ahead < 0) & (view.spacing_m < FAR_SPACING_M)  # an acceleration lane's end
        valid = (ahead >= 0) | wall
        gap = np.where(wall, view.spacing_m, view.gap_m)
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
                spacing_m=float(view.spacing_m[i]) if seen else 0.0,
                ahead_speed_mps=float(view.ahead_speed_mps[i]) if seen else 0.0,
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
            )
        )
    return out


def finish(sim: Engine, view: View, reported: Mapping[int, ReportedState]) -> None:
    """The world's end of a step: plan the vehicles the CAVs did not report, move everyone."""
    if isinstance(sim, Simulation):
        assert isinstance(view, StepView)
        which = np.array([v not in reported for v in view.vehicle_id.tolist()], bool)
        sim.finish_step(view, sim.plan(view, which).accel_mps2, reported)
    else:
        assert isinstance(view, Neighbours)
        sim.finish_step(view, sim.plan(view), reported)  # the reported ones are overwritten


def embedded_step(sim: Engine, view: View) -> None:
    """The rest of an embedded step after `begin_step`: formation, planning, motion."""
    if isinstance(sim, Simulation):
        assert isinstance(view, StepView)
        sim.form_platoons(view)
    else:
        assert isinstance(view, Neighbours)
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
