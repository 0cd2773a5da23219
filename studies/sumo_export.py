"""Export a corridor scenario to Eclipse SUMO and run it there (optional; `requirements-sumo.txt`).

Pure Python (no ROS, no numpy beyond the demand draw); SUMO itself is only needed to build the
network (`netconvert`) and to run (`sumo`, TraCI and simpla from SUMO_HOME/tools), all found
through the `sumo` package of the `eclipse-sumo` wheel (`sumo.SUMO_HOME`).

What is written (`export_corridor`), from a `SimConfig`:
- **network**: plain XML nodes/edges/connections -> `netconvert`. One edge per link (`L<i>`),
  `lanes` lanes at v_f. A link with an on-ramp starts with an edge `L<i>_acc` of `length_m` with
  one more lane on the right (SUMO lane 0, the acceleration lane, which has no successor: entering
  vehicles must merge before it ends, as in ours); an off-ramp is a one-lane edge `<name>` leaving
  the end of its link from main lane 0 (vehicles arrive on entering it, i.e. at the diverge, as
  ours are booked there). Main lane k (0 = rightmost) is SUMO lane k (+1 on an `_acc` edge).
  Edge lengths are set exactly and the network has no internal (junction) lanes, which would
  add about 8 m per node to every route (3051 m instead of 3000 m on corridor_small).
- **platooning lanes**: simpla has no lane option. With dedicated platooning lanes
  (`lane_change.cav_lanes: dedicated`) they are expressed as lane permissions: CAVs (vClass
  `custom1`) may not use the main lanes outside the platooning lanes, except on the links where
  they must (a link with an on-ramp, where they merge in, and a link ending in an off-ramp, where
  they leave from lane 0). In the paper's reading (the default) CAVs use every lane, and simpla
  forms platoons on any of them.
- **demand**: the very arrivals of our engine (`platoon.road.corridor.draw_arrivals` with the
  scenario's seed, OD table, penetration and `demand.until_s`), one `<vehicle>` each with the same
  id (`v<id>`), origin, destination and class, so both systems see identical demand. A vehicle
  that cannot enter waits (SUMO's insertion backlog = our origin queue); travel time counts from
  the actual entry in both.
- **vehicle types**: `human` = Krauss (SUMO's default model, and the closest to our RPA: both take
  the minimum of an acceleration-limited speed, the desired speed and a Gipps-type safe speed;
  sigma = 0 since ours is deterministic; tau and minGap fitted to the Van Aerde road: minGap =
  s_j - L, tau = (1/k_c - s_j) / v_c so the equilibrium passes through capacity (q_c at v_c)).
  `cav` = `carFollowModel="CACC"` with tau = h_des + s_j / v_f (the platoon's saturation
  headway, as the brief asks; `cav_tau_s` overrides), same minGap, length 4.88 m, accel = our
  a_max (eq 5) at v_c, decel = b_desired, emergencyDecel = -a_min (eq 6). speedFactor 1 and
  speedDev 0 for both (SUMO's default spreads desired speeds by 10 %).
- **simpla** (`simpla.cfg.xml`) when the configuration platoons: `maxVehicles` = max platoon size,
  `catchupDist` = our join range, `maxPlatoonGap` = the CACC steady gap at the catch-up speed
  plus our join tolerance (useHeadway false, distances), catch-up speed factor 1.07.
- **`corridor.sumocfg`**: step 0.1 s, ballistic update (ours integrates constant acceleration over
  a step), tripinfo output with the emissions device on every vehicle, statistics in the log.

Fuel: SUMO's default emission model for a passenger car (`DEFAULT_EMISSION_CLASS`, HBEFA, not
VT-CPFM), `fuel_abs` in mg, converted with `GASOLINE_DENSITY_MG_PER_L`.

Where it is done: SUMO is found and the vTypes derived in `studies.sumo_tools`, the network is
written in `studies.sumo_network`, and `studies.sumo_run.run_sumo(scenario, out_dir,
penetration, seed)` exports, runs (TraCI + simpla when the run platoons, plain `sumo`
otherwise), parses `tripinfo.xml` and returns the measures (means for all / CAV / non-CAV), wall
time and SUMO's vehicle updates per second.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from platoon.engine import SimConfig
from platoon.road.demand import draw_arrivals
from platoon.types import VehicleClass
from studies.sumo_network import fmt_number, route_edges, write_network, write_xml
from studies.sumo_tools import (
    CAV_VCLASS,
    DEFAULT_EMISSION_CLASS,
    SumoTools,
    SumoTypes,
    platoons,
    require_sumo,
    sumo_types,
)


@dataclass(frozen=True)
class SumoExport:
    """The files of one exported run and what was planned."""

    directory: Path
    sumocfg: Path
    net: Path
    routes: Path
    simpla_cfg: Path | None  #: None when the run does not platoon
    tripinfo: Path
    log: Path
    types: SumoTypes
    vehicle_class: dict[str, int]  #: SUMO vehicle id -> VehicleClass value
    od_of: dict[str, tuple[int, int]]  #: SUMO vehicle id -> (origin, destination) indices
    end_s: float


def _vtype(root: ET.Element, vid: str, model: str, tau: float, t: SumoTypes, vclass: str) -> None:
    attrs = {
        "id": vid,
        "vClass": vclass,
        "carFollowModel": model,
        "length": fmt_number(t.length_m),
        "minGap": fmt_number(t.min_gap_m),
        "tau": fmt_number(tau),
        "accel": fmt_number(t.accel_mps2),
        "decel": fmt_number(t.decel_mps2),
        "emergencyDecel": fmt_number(t.emergency_decel_mps2),
        "apparentDecel": fmt_number(t.decel_mps2),
        "speedFactor": "1",
        "speedDev": "0",
        "emissionClass": DEFAULT_EMISSION_CLASS,
    }
    if model == "Krauss":
        attrs["sigma"] = "0"
    ET.SubElement(root, "vType", attrs)


def export_corridor(
    config: SimConfig,
    out_dir: str | Path,
    tools: SumoTools | None = None,
    cav_tau_s: float | None = None,
    control_rate_hz: float = 1.0,
) -> SumoExport:
    """Write the SUMO network, routes, simpla and sumocfg files for `config` into `out_dir`."""
    tools = tools or require_sumo()
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    c = config.corridor
    net = write_network(config, out, tools)
    t = sumo_types(config, cav_tau_s)
    use_simpla = platoons(config)
    restrict = (
        use_simpla
        and config.lane_change.dedicated
        and 0 < len(config.policy.platooning_lanes(c.lanes)) < c.lanes
    )

    until = min(config.duration_s, config.demand_until_s)
    arr = draw_arrivals(c, config.od, config.cav_share, until, config.seed, config.poisson)
    routes = ET.Element("routes")
    _vtype(routes, "human", "Krauss", t.human_tau_s, t, "passenger")
    if use_simpla:
        _vtype(routes, "cav", "CACC", t.cav_tau_s, t, CAV_VCLASS if restrict else "passenger")
    else:  # no platooning: CAVs drive as humans (as in ours)
        _vtype(routes, "cav", "Krauss", t.human_tau_s, t, "passenger")
    paths: dict[tuple[int, int], str] = {}
    for o in range(len(c.origins)):
        for d in range(len(c.destinations)):
            if c.reachable(o, d):
                rid = f"r_{c.origins[o]}_{c.destinations[d]}"
                paths[(o, d)] = rid
                ET.SubElement(routes, "route", id=rid, edges=" ".join(route_edges(c, o, d)))
    classes: dict[str, int] = {}
    od_of: dict[str, tuple[int, int]] = {}
    ramp_speed = {i + 1: r.entry_speed_mps for i, r in enumerate(c.on_ramps)}
    for k in range(arr.time_s.size):
        vid = f"v{k + 1}"
        o, d = int(arr.origin[k]), int(arr.destination[k])
        cls = int(arr.vehicle_class[k])
        classes[vid] = cls
        od_of[vid] = (o, d)
        attrs = {
            "id": vid,
            "type": "cav" if cls == VehicleClass.CAV else "human",
            "route": paths[(o, d)],
            "depart": f"{float(arr.time_s[k]):.2f}",
            "departPos": "base",
        }
        if o == 0:  # "best": the lanes that go furthest (an early exit: lane 0), least occupied
            attrs |= {"departLane": "best", "departSpeed": "max"}
        else:  # on the acceleration lane, at most the ramp's entry speed
            attrs |= {"departLane": "0", "departSpeed": fmt_number(ramp_speed[o])}
        if d != len(c.off_ramps):
            attrs["arrivalPos"] = "0"
        ET.SubElement(routes, "vehicle", attrs)
    routes_path = out / "corridor.rou.xml"
    write_xml(routes, routes_path)

    simpla_path: Path | None = None
    if use_simpla:
        p = config.model.platooning
        max_size = config.policy.max_size
        catchup_speed = p.catchup_speed_factor * t.free_speed_mps
        cfg = ET.Element("configuration")
        values = {
            "controlRate": fmt_number(control_rate_hz),
            "vehicleSelectors": "cav",
            "maxVehicles": str(max_size if max_size is not None else 1_000_000),
            "maxPlatoonGap": fmt_number(
                t.min_gap_m + t.cav_tau_s * catchup_speed + p.join_tolerance_m
            ),
            "catchupDist": fmt_number(p.join_range_m),
            "useHeadway": "false",
            "platoonSplitTime": "3.0",
            "verbosity": "1",
        }
        for tag, value in values.items():
            ET.SubElement(cfg, tag, value=value)
        sf = fmt_number(p.catchup_speed_factor)
        ET.SubElement(
            cfg,
            "speedFactor",
            original="1.0",
            leader="1.0",
            follower="1.0",
            catchup=sf,
            catchupFollower=sf,
        )
        ET.SubElement(
            cfg,
            "vTypeMap",
            original="cav",
            leader="cav",
            follower="cav",
            catchup="cav",
            catchupFollower="cav",
        )
        simpla_path = out / "simpla.cfg.xml"
        write_xml(cfg, simpla_path)

    tripinfo, log = out / "tripinfo.xml", out / "sumo.log"
    sumocfg = ET.Element("configuration")
    inp = ET.SubElement(sumocfg, "input")
    ET.SubElement(inp, "net-file", value=net.name)
    ET.SubElement(inp, "route-files", value=routes_path.name)
    tm = ET.SubElement(sumocfg, "time")
    ET.SubElement(tm, "begin", value="0")
    ET.SubElement(tm, "end", value=fmt_number(config.duration_s))
    ET.SubElement(tm, "step-length", value=fmt_number(config.model.step_s))
    proc = ET.SubElement(sumocfg, "processing")
    ET.SubElement(proc, "step-method.ballistic", value="true")
    ET.SubElement(proc, "collision.action", value="warn")
    ET.SubElement(proc, "collision.check-junctions", value="true")
    rnd = ET.SubElement(sumocfg, "random_number")
    ET.SubElement(rnd, "seed", value=str(config.seed))
    output = ET.SubElement(sumocfg, "output")
    ET.SubElement(output, "tripinfo-output", value=tripinfo.name)
    dev = ET.SubElement(sumocfg, "emissions")
    ET.SubElement(dev, "device.emissions.probability", value="1")
    rep = ET.SubElement(sumocfg, "report")
    ET.SubElement(rep, "duration-log.statistics", value="true")
    ET.SubElement(rep, "no-step-log", value="true")
    ET.SubElement(rep, "log", value=log.name)
    sumocfg_path = out / "corridor.sumocfg"
    write_xml(sumocfg, sumocfg_path)
    return SumoExport(
        out,
        sumocfg_path,
        net,
        routes_path,
        simpla_path,
        tripinfo,
        log,
        t,
        classes,
        od_of,
        config.duration_s,
    )
