"""A run's sanity budget: its size estimated from the scenario before anything starts, and
refused (`RunTooLargeError`, one line with the estimate) when it would take hours, fill the disk or
start more CAV processes than a host holds. `platoon run --force` skips the check.

The rates are this project's measurements on a shared 2-core machine (README, Performance, and
the recordings of scenarios/default.yaml and corridor_small.yaml), rounded to the slow side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from platoon.engine.config import SimConfig
from platoon.errors import RunTooLargeError

EMBEDDED_STEP_S = 1.5e-3  #: wall time per step, engine and recording (corridor_small: 1.5 ms)
EMBEDDED_VEHICLE_STEP_S = 2e-6  #: per vehicle and step (0.5 M vehicle updates per second)
DISTRIBUTED_STEP_S = 5e-3  #: per lockstep step: world, coordinator and recorder over DDS
DISTRIBUTED_CAV_STEP_S = 3e-3  #: per CAV on the road and step (100 CAV nodes: RTF 0.35)
CAV_PROCESS_START_S = 0.5  #: start-up of one CAV process (two cores)
EMBEDDED_BYTES_PER_VEHICLE_STEP = 30.0  #: run.mcap, /world/state (default.yaml: 25 B)
DISTRIBUTED_BYTES_PER_VEHICLE_STEP = 90.0  #: with beacons, sensing, commands (default: 75 B)
MAX_WALL_S = 3600.0  #: refuse a run estimated to take more than an hour of wall time
DISK_SHARE = 0.5  #: refuse a recording estimated to fill more than this share of free space
MAX_CAV_PROCESSES = 120  #: a host's DDS domain holds about 120 participants (README)


@dataclass(frozen=True)
class Estimate:
    """What a run would cost, roughly."""

    steps: int
    trips: float  #: expected arrivals
    on_road: float  #: mean vehicles on the road while it carries traffic
    vehicle_steps: float
    cav_processes: int  #: distributed: one per `cavs_per_process` planned CAVs (0 embedded)
    wall_s: float
    recording_bytes: float

    def describe(self) -> str:
        """One line: the figures the budget is checked on."""
        procs = f", {self.cav_processes} CAV processes" if self.cav_processes else ""
        return (
            f"about {self.steps:.3g} steps x {self.on_road:.3g} vehicles on the road = "
            f"{self.vehicle_steps:.3g} vehicle-steps, {_duration(self.wall_s)} of wall time, "
            f"a {_size(self.recording_bytes)} recording{procs}"
        )


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    if seconds < 3 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.0f} days"


def _size(nbytes: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if nbytes >= scale:
            return f"{nbytes / scale:.1f} {unit}"
    return f"{nbytes:.0f} B"


def estimate(config: SimConfig, mode: str, cavs_per_process: int = 1) -> Estimate:
    """The size of a run of `config` in `mode` (embedded, lockstep or realtime)."""
    model, corridor = config.model, config.corridor
    steps = max(config.steps, 1)
    demand_s = min(config.demand_until_s, config.duration_s)
    flow_vps = sum(f.flow_vph for f in config.od) / 3600.0
    trips = flow_vps * demand_s
    # Arrivals beyond the main lanes' capacity wait at their origin, off the road.
    entering_vps = min(flow_vps, corridor.lanes * model.road.saturation_flow_vps)
    trip_s = corridor.length_m / model.road.capacity_speed_mps
    jam = corridor.lanes * corridor.length_m * model.road.jam_density_vpm
    on_road = min(entering_vps * trip_s, jam, trips)
    busy_s = min(config.duration_s, demand_s + trip_s)
    vehicle_steps = on_road * busy_s / model.step_s
    if mode == "embedded":
        processes = 0
        wall_s = steps * EMBEDDED_STEP_S + vehicle_steps * EMBEDDED_VEHICLE_STEP_S
        recording = vehicle_steps * EMBEDDED_BYTES_PER_VEHICLE_STEP
    else:
        processes = math.ceil(config.cav_share * trips / max(cavs_per_process, 1))
        cav_steps = config.cav_share * vehicle_steps
        stepping_s = steps * DISTRIBUTED_STEP_S + cav_steps * DISTRIBUTED_CAV_STEP_S
        if mode == "realtime":  # on wall-clock timers: the run takes its simulated time
            stepping_s = max(stepping_s, config.duration_s)
        wall_s = processes * CAV_PROCESS_START_S + stepping_s
        recording = vehicle_steps * DISTRIBUTED_BYTES_PER_VEHICLE_STEP
    return Estimate(steps, trips, on_road, vehicle_steps, processes, wall_s, recording)


def cavs_per_process_for(config: SimConfig, mode: str) -> int:
    """The fewest CAV nodes per process that keep a distributed run within MAX_CAV_PROCESSES."""
    one_each = estimate(config, mode, 1).cav_processes
    return max(1, math.ceil(one_each / MAX_CAV_PROCESSES))


def check(
    config: SimConfig, mode: str, *, cavs_per_process: int = 1, free_bytes: float | None = None
) -> Estimate:
    """The estimate, or `RunTooLargeError` if the run would take hours, fill the disk (`free_bytes`
    where the recording goes, if known) or start more CAV processes than a host holds."""
    est = estimate(config, mode, cavs_per_process)
    problems = []
    if est.wall_s > MAX_WALL_S:
        problems.append(f"over {MAX_WALL_S / 3600:g} h of wall time")
    if free_bytes is not None and est.recording_bytes > DISK_SHARE * free_bytes:
        problems.append(f"over {DISK_SHARE:.0%} of the {_size(free_bytes)} free for --out")
    if est.cav_processes > MAX_CAV_PROCESSES:
        need = math.ceil(est.cav_processes * max(cavs_per_process, 1) / MAX_CAV_PROCESSES)
        problems.append(
            f"over the {MAX_CAV_PROCESSES} processes a host's DDS domain holds "
            f"(--cavs-per-process {need} would do)"
        )
    if problems:
        raise RunTooLargeError(
            f"the run is too large: {est.describe()}; {'; '.join(problems)} "
            "(shorten duration_s, lower the demand, or --force to run it anyway)"
        )
    return est
