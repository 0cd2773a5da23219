"""The optional SUMO side-by-side export (`studies.sumo_*`); skipped without eclipse-sumo."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections import Counter
from dataclasses import replace
from pathlib import Path

import pytest

from platoon.engine import SimConfig
from platoon.scenario import load
from platoon.types import VehicleClass
from studies.sumo_export import export_corridor
from studies.sumo_run import parse_tripinfo, run_export, run_sumo
from studies.sumo_tools import CAV_VCLASS, DEFAULT_EMISSION_CLASS, find_sumo, import_sumo_tools

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "corridor_small.yaml"

pytestmark = pytest.mark.skipif(
    find_sumo() is None,
    reason="eclipse-sumo is not installed (optional: ./dev exec pip install -r "
    "requirements-sumo.txt)",
)


def _short(penetration: float, until_s: float = 60.0, duration_s: float = 200.0) -> SimConfig:
    config = load(SCENARIO)
    return replace(
        config, cav_share=penetration, demand_until_s=until_s, duration_s=duration_s, seed=3
    )


def test_network_builds_with_netconvert(tmp_path: Path) -> None:
    config = _short(0.5)
    free = export_corridor(config, tmp_path / "free")  # the paper's reading: no permissions
    net = ET.parse(free.net).getroot()
    assert not [ln for ln in net.iter("lane") if CAV_VCLASS in ln.get("disallow", "")]
    dedicated = replace(config, lane_change=replace(config.lane_change, cav_lanes="dedicated"))
    export = export_corridor(dedicated, tmp_path)
    net = ET.parse(export.net).getroot()
    edges = {e.get("id"): e for e in net.iter("edge") if e.get("function") != "internal"}
    assert set(edges) == {"L0", "L1_acc", "L1", "L2", "L3", "L4", "L5", "off3"}
    lanes = {k: e.findall("lane") for k, e in edges.items()}
    assert len(lanes["L1_acc"]) == 4 and len(lanes["L0"]) == 3 and len(lanes["off3"]) == 1
    for k, ls in lanes.items():
        if k != "off3":
            assert all(float(x.get("speed", 0)) == pytest.approx(100 / 3.6, abs=0.01) for x in ls)
    cons = [
        (c.get("from"), c.get("fromLane"), c.get("to"), c.get("toLane"))
        for c in net.iter("connection")
        if not str(c.get("from")).startswith(":")
    ]
    # the acceleration lane (L1_acc lane 0) ends; main lane k continues as lane k + 1 there
    assert not [c for c in cons if c[0] == "L1_acc" and c[1] == "0"]
    assert ("L0", "0", "L1_acc", "1") in cons and ("L1_acc", "1", "L1", "0") in cons
    # the off-ramp leaves from main lane 0 only
    assert [c for c in cons if c[2] == "off3"] == [("L3", "0", "off3", "0")]
    # configuration E on dedicated lanes: CAVs keep off lane 0 except on the ramp links (1, 3)
    for edge, banned in (("L0", True), ("L2", True), ("L1", False), ("L3", False)):
        disallow = lanes[edge][0].get("disallow", "")
        assert (CAV_VCLASS in disallow) is banned, edge
        assert CAV_VCLASS not in lanes[edge][1].get("disallow", "")


def test_short_run_parses_every_trip_and_matches_the_demand(tmp_path: Path) -> None:
    config = _short(0.5)
    export = export_corridor(config, tmp_path)
    result = run_export(export)
    assert result["simpla"] and result["collisions"] == 0 and result["teleports"] == 0
    n_xml = sum(1 for el in ET.parse(export.tripinfo).getroot() if el.tag == "tripinfo")
    trips = parse_tripinfo(export)
    assert trips.size == n_xml == result["vehicles_finished"]
    # everyone left by the end (60 s of demand, 200 s run)
    assert result["vehicles_finished"] == result["vehicles_planned"] == len(export.vehicle_class)
    assert result["moe"]["cav"]["vehicles"] + result["moe"]["non_cav"]["vehicles"] == trips.size
    # per OD pair within Poisson tolerance of flow x demand duration
    c = config.corridor
    counts = Counter(zip(trips["origin"].tolist(), trips["destination"].tolist(), strict=True))
    for flow in config.od:
        key = (c.origins.index(flow.origin), c.destinations.index(flow.destination))
        mean = flow.flow_vph / 3600.0 * config.demand_until_s
        assert abs(counts[key] - mean) <= 4.0 * math.sqrt(mean) + 1.0, (flow, counts[key])
    cav = trips["vehicle_class"] == VehicleClass.CAV
    assert 0 < cav.sum() < trips.size
    m = result["moe"]["all"]
    assert m["travel_time_s"] > c.length_m / (100 / 3.6) * 0.8
    assert m["fuel_l"] > 0 and m["delay_s"] > -5.0
    assert result["fuel_model"].startswith(f"SUMO {DEFAULT_EMISSION_CLASS}")
    assert result["updates_per_s"] and result["updates_per_s"] > 0


def test_run_sumo_without_platooning_runs_plain_sumo(tmp_path: Path) -> None:
    result = run_sumo(SCENARIO, tmp_path, 0.0, 3, until_s=60.0, duration_s=200.0)
    assert not result["simpla"]
    assert result["vehicles_finished"] == result["vehicles_planned"] > 0
    assert result["moe"]["cav"]["vehicles"] == 0
    assert result["sumo_ups"] and result["sumo_ups"] > 0


def test_default_emission_class_is_sumos(tmp_path: Path) -> None:
    """The emission class written into the vTypes is what SUMO gives a vType without one."""
    tools = find_sumo()
    assert tools is not None
    export = export_corridor(_short(0.0), tmp_path)
    routes = tmp_path / "bare.rou.xml"
    routes.write_text('<routes><vType id="bare"/></routes>', encoding="utf-8")
    traci, _ = import_sumo_tools(tools)
    label = f"emission-{tmp_path.name}"
    cmd = [str(tools.sumo), "-n", str(export.net), "-r", str(routes), "--end", "1"]
    traci.start(cmd, label=label)
    try:
        assert traci.getConnection(label).vehicletype.getEmissionClass("bare") == (
            DEFAULT_EMISSION_CLASS
        )
    finally:
        traci.getConnection(label).close()
