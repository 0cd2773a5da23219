"""Running an exported corridor in SUMO and reading back what it measured.

`run_export` runs the files of `studies.sumo_export` (TraCI + simpla when the run platoons,
plain `sumo` otherwise), `parse_tripinfo` turns `tripinfo.xml` into our trip measures (delay as
eq 18, fuel from SUMO's HBEFA mass), `parse_log` reads SUMO's end-of-run statistics, and
`run_sumo` does all of it for a scenario file, penetration and seed.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import time
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from platoon.metrics import moe
from platoon.scenario import load
from studies.sumo_export import SumoExport, export_corridor
from studies.sumo_tools import (
    DEFAULT_EMISSION_CLASS,
    GASOLINE_DENSITY_MG_PER_L,
    SumoTools,
    import_sumo_tools,
    require_sumo,
)

TRIPINFO_DTYPE = np.dtype(
    [
        ("vehicle_class", np.int64),
        ("origin", np.int64),
        ("destination", np.int64),
        ("travel_time_s", np.float64),
        ("delay_s", np.float64),  #: eq 18: duration - routeLength / v_f
        ("time_loss_s", np.float64),  #: SUMO's timeLoss (relative to its own speedFactor x v_f)
        ("fuel_l", np.float64),
        ("distance_m", np.float64),
        ("depart_delay_s", np.float64),
    ]
)


def parse_tripinfo(export: SumoExport) -> np.ndarray:
    """One TRIPINFO_DTYPE row per `<tripinfo>`: duration, delay, timeLoss, fuel (mg -> L).

    `delay_s` is our eq 18 over the trip, sum (v_f - v) / v_f dt = duration - distance / v_f
    (exactly, as the integral of v is the distance); SUMO's own timeLoss is measured against each
    vehicle's current speedFactor x v_f, so a catching-up CAV (1.07 v_f) loses time in it where it
    gains in eq 18; it is kept as `time_loss_s`."""
    v_f = export.types.free_speed_mps
    rows: list[tuple[int, int, int, float, float, float, float, float, float]] = []
    for _, el in ET.iterparse(export.tripinfo):
        if el.tag != "tripinfo":
            continue
        vid = el.attrib["id"]
        em = el.find("emissions")
        fuel_mg = float(em.attrib["fuel_abs"]) if em is not None else math.nan
        o, d = export.od_of[vid]
        duration, distance = float(el.attrib["duration"]), float(el.attrib["routeLength"])
        rows.append(
            (
                export.vehicle_class[vid],
                o,
                d,
                duration,
                duration - distance / v_f,
                float(el.attrib["timeLoss"]),
                fuel_mg / GASOLINE_DENSITY_MG_PER_L,
                distance,
                float(el.attrib["departDelay"]),
            )
        )
        el.clear()
    return np.array(rows, dtype=TRIPINFO_DTYPE)


_STAT = {
    "ups": re.compile(r"UPS:\s*([0-9.eE+-]+)"),
    "sumo_duration_s": re.compile(r"^\s*Duration:\s*([0-9.]+)\s*s", re.MULTILINE),
    "traci_duration_s": re.compile(r"TraCI-Duration:\s*([0-9.]+)\s*s"),
    "teleports": re.compile(r"Teleports:\s*(\d+)"),
    "collisions": re.compile(r"Collisions:\s*(\d+)"),
    "emergency_stops": re.compile(r"Emergency Stops:\s*(\d+)"),
    "emergency_braking": re.compile(r"Emergency Braking:\s*(\d+)"),
}


def parse_log(log: Path) -> dict[str, float]:
    """SUMO's end-of-run statistics (`duration-log.statistics`) from its log."""
    text = log.read_text(encoding="utf-8", errors="replace") if log.is_file() else ""
    out: dict[str, float] = {}
    for key, pattern in _STAT.items():
        found = pattern.findall(text)
        if found:
            out[key] = float(found[-1])
    return out


def run_export(export: SumoExport, tools: SumoTools | None = None) -> dict[str, Any]:
    """Run an exported scenario; TraCI + simpla when it has a simpla config, else plain sumo."""
    tools = tools or require_sumo()
    cmd = [str(tools.sumo), "-c", str(export.sumocfg)]
    vehicle_steps = 0
    steps = 0
    emission_class = DEFAULT_EMISSION_CLASS
    loop_s = math.nan
    start = time.perf_counter()
    if export.simpla_cfg is None:
        subprocess.run(cmd, check=True, capture_output=True, cwd=export.directory)
    else:
        traci, simpla = import_sumo_tools(tools)
        label = f"platoon-{os.getpid()}-{time.monotonic_ns()}"
        # traci.start polls the new server's port once a second: not part of the simulation
        traci.start(cmd, label=label, stdout=subprocess.DEVNULL)
        loop_start = time.perf_counter()
        conn = traci.getConnection(label)
        traci.switch(label)
        try:
            simpla.load(str(export.simpla_cfg))
            end = export.end_s - 1e-9  # to the end, as plain sumo and our engine do
            while conn.simulation.getTime() < end:
                conn.simulationStep()
                steps += 1
                vehicle_steps += conn.vehicle.getIDCount()
            emission_class = str(conn.vehicletype.getEmissionClass("human"))
            simpla.stop()
            loop_s = time.perf_counter() - loop_start
        finally:
            conn.close()
    wall = time.perf_counter() - start
    if export.simpla_cfg is None:
        loop_s = wall
    stats = parse_log(export.log)
    if not vehicle_steps and "ups" in stats and "sumo_duration_s" in stats:
        # plain sumo: its vehicle-steps are UPS x its own duration
        vehicle_steps = round(stats["ups"] * stats["sumo_duration_s"])
    trips = parse_tripinfo(export)
    measures = moe(trips)
    fuel_known = bool(trips.size) and bool(np.isfinite(trips["fuel_l"]).all())
    result: dict[str, Any] = {
        "vehicles_planned": len(export.vehicle_class),
        "vehicles_finished": int(trips.size),
        "moe": measures,
        "wall_s": wall,  #: export excluded; start-up, run, shut-down included
        "loop_s": loop_s,  #: the stepping alone (TraCI: after the connection is up)
        "sumo_ups": stats.get("ups"),
        "sumo_duration_s": stats.get("sumo_duration_s"),
        "traci_duration_s": stats.get("traci_duration_s"),
        "time_loss_s": float(trips["time_loss_s"].mean()) if trips.size else None,
        "distance_m": float(trips["distance_m"].mean()) if trips.size else None,
        "teleports": int(stats.get("teleports", 0)),
        "collisions": int(stats.get("collisions", 0)),
        "emergency_braking": int(stats.get("emergency_braking", 0)),
        "traci_steps": steps,
        "vehicle_steps": vehicle_steps,
        "updates_per_s": vehicle_steps / loop_s if loop_s > 0.0 else None,
        "fuel_model": f"SUMO {emission_class} (HBEFA; not VT-CPFM)" if fuel_known else None,
        "simpla": export.simpla_cfg is not None,
        "cav_tau_s": export.types.cav_tau_s,
        "human_tau_s": export.types.human_tau_s,
        "directory": str(export.directory),
    }
    return result


def run_sumo(
    scenario_path: str | Path,
    out_dir: str | Path,
    penetration: float,
    seed: int,
    *,
    until_s: float | None = None,
    duration_s: float | None = None,
    cav_tau_s: float | None = None,
) -> dict[str, Any]:
    """Export corridor scenario `scenario_path` with the given market penetration and seed to
    `out_dir`, run it in SUMO and return its measures (see `run_export`)."""
    config = load(scenario_path)
    config = replace(config, cav_share=penetration, seed=seed)
    if until_s is not None:
        config = replace(config, demand_until_s=until_s)
    if duration_s is not None:
        config = replace(config, duration_s=duration_s)
    tools = require_sumo()
    export = export_corridor(config, out_dir, tools, cav_tau_s=cav_tau_s)
    result = run_export(export, tools)
    result |= {"penetration": penetration, "seed": seed}
    return result
