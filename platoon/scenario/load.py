"""Scenario files in, a validated `platoon.engine.config.SimConfig` out, or one `ScenarioError`.

One schema (`platoon.scenario.schema`) for every road, in two forms. A single-lane file
(`road.length_m`, `demand.flow_vph`) becomes `single_lane(...)`; a corridor file (a `corridor`
section or `demand.od`) adds links, lanes, ramps, an OD table, the platooning configuration and
`lane_change` (see `scenarios/corridor_small.yaml`). Both take `incidents` and `fleet`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from platoon.behaviour.degradation import Degradation
from platoon.behaviour.lanechange.base import LaneChange
from platoon.behaviour.misbehaviour import Plausibility
from platoon.comms.channel import Channel
from platoon.comms.freshness import Freshness
from platoon.comms.radar import Radar
from platoon.engine.config import (
    PAPER_CONFIGURATIONS,
    Demand,
    Fleet,
    Incident,
    LanePolicy,
    Overrides,
    PlatoonPolicy,
    SimConfig,
    V2x,
    single_lane,
)
from platoon.errors import ScenarioError
from platoon.model.params import (
    Controller,
    FollowerSteadyState,
    Fuel,
    Model,
    Platooning,
    Road,
    Vehicle,
    kmh,
)
from platoon.road.corridor import END, START, Corridor, OdFlow, OffRamp, OnRamp
from platoon.scenario import schema as s
from platoon.scenario.document import read
from platoon.types import VehicleClass


def is_corridor(raw: Mapping[Any, Any]) -> bool:
    """A corridor document (a `corridor` section or an OD table), else a single-lane one."""
    demand = raw.get("demand")
    return "corridor" in raw or (isinstance(demand, Mapping) and "od" in demand)


def parse(raw: Any) -> SimConfig:
    """Validate a scenario document (parsed YAML) of either form and build its configuration."""
    if not isinstance(raw, Mapping):
        raise ScenarioError("scenario", "must be a mapping of sections")
    corridor_form = is_corridor(raw)
    sections = s.CORRIDOR_SECTIONS if corridor_form else s.SINGLE_LANE_SECTIONS
    for key in raw:
        if key not in sections:
            raise ScenarioError(s.key_name(key), "unknown field")
    for key in ("name", "description"):
        s.text(raw, key)
    top = s.section({k: raw[k] for k in s.SPEC_TOP if k in raw}, "", s.SPEC_TOP)
    if top["duration_s"] < top["step_s"]:
        raise ScenarioError(
            "duration_s",
            f"must be at least step_s = {top['step_s']:g} s (one step), "
            f"got {s.excerpt(top['duration_s'])}",
        )
    road_raw = s.mapping(raw.get("road"), "road")
    if corridor_form and "length_m" in road_raw:
        raise ScenarioError("road.length_m", "unknown field (the corridor's links set the length)")
    model, road_values = _model(raw, road_raw, top, corridor_form)
    fleet = _fleet(raw.get("fleet"), model.step_s)
    v2x = _v2x(raw, model.step_s)
    if not corridor_form:
        length_m = road_values["length_m"]
        d = s.section(raw.get("demand"), "demand", s.SPEC_DEMAND)
        demand = Demand(d["flow_vph"], d["cav_share"], d["arrivals"] == "poisson", d["until_s"])
        return single_lane(
            model=model,
            road_length_m=length_m,
            duration_s=top["duration_s"],
            demand=demand,
            incidents=_incidents(raw.get("incidents"), length_m, 1, top["duration_s"]),
            seed=int(top["seed"]),
            fleet=fleet,
            v2x=v2x,
        )
    corridor = _corridor(raw.get("corridor"))
    demand_raw = s.mapping(raw.get("demand"), "demand")
    rest = {k: v for k, v in demand_raw.items() if k != "od"}
    d = s.section(rest, "demand", s.SPEC_CORRIDOR_DEMAND)
    lc = s.section(raw.get("lane_change"), "lane_change", s.SPEC_LANE_CHANGE)
    lc["yield_lookback"] = int(lc["yield_lookback"])
    return SimConfig(
        model=model,
        corridor=corridor,
        od=_od(demand_raw.get("od"), corridor),
        cav_share=d["cav_share"],
        poisson=d["arrivals"] == "poisson",
        demand_until_s=d["until_s"],
        duration_s=top["duration_s"],
        seed=int(top["seed"]),
        policy=_policy(s.mapping(raw.get("platooning"), "platooning")),
        lane_change=LaneChange(**lc),
        incidents=_incidents(
            raw.get("incidents"), corridor.length_m, corridor.lanes, top["duration_s"]
        ),
        fleet=fleet,
        v2x=v2x,
    )


def _v2x(raw: Mapping[Any, Any], step_s: float) -> V2x:
    """The channel, radar, degradation and plausibility sections."""
    channel = Channel(**s.section(raw.get("channel"), "channel", s.SPEC_CHANNEL))
    degradation = Degradation(
        **s.section(raw.get("degradation"), "degradation", s.SPEC_DEGRADATION)
    )
    plausibility = Plausibility(
        **s.section(raw.get("plausibility"), "plausibility", s.SPEC_PLAUSIBILITY)
    )
    radar = Radar(**s.section(raw.get("radar"), "radar", s.SPEC_RADAR))
    security = Freshness(**s.section(raw.get("security"), "security", s.SPEC_SECURITY))
    return V2x(channel, radar, degradation, plausibility, security)


def load(path: str | Path) -> SimConfig:
    """Read (safely, within limits) and validate a scenario file of either form."""
    return parse(read(path))


# ---- shared sections ------------------------------------------------------------------------
def _model(
    raw: Mapping[Any, Any], road_raw: Mapping[Any, Any], top: dict[str, Any], corridor: bool
) -> tuple[Model, dict[str, Any]]:
    """road (per lane), vehicle, controller, platooning (formation), fuel, step_s; and the road
    section's values."""
    road_spec = {k: v for k, v in s.SPEC_ROAD.items() if not (corridor and k == "length_m")}
    r = s.section(road_raw, "road", road_spec)
    if r["capacity_speed_kmh"] >= r["free_speed_kmh"]:
        raise ScenarioError("road.capacity_speed_kmh", "must be below road.free_speed_kmh")
    road = Road(
        free_speed_mps=kmh(r["free_speed_kmh"]),
        capacity_speed_mps=kmh(r["capacity_speed_kmh"]),
        saturation_flow_vps=r["saturation_flow_vphpl"] / 3600.0,
        jam_density_vpm=r["jam_density_vpkmpl"] / 1000.0,
        grade=r["grade"],
        friction_coefficient=r["friction_coefficient"],
        rolling_c0=r["rolling_c0"],
    )
    vf, vc = road.free_speed_mps, road.capacity_speed_mps
    kj, qc = road.jam_density_vpm, road.saturation_flow_vps
    if vc < 0.5 * vf:
        raise ScenarioError(
            "road.capacity_speed_kmh",
            "must be at least half of free_speed_kmh (Van Aerde c1 >= 0)",
        )
    if qc >= kj * vc * vc / vf:
        raise ScenarioError(
            "road.saturation_flow_vphpl",
            f"must be below k_j v_c^2 / v_f = {3600 * kj * vc * vc / vf:.0f} veh/h "
            "(Van Aerde c3 > 0)",
        )
    vehicle = replace(Vehicle(), **s.section(raw.get("vehicle"), "vehicle", s.SPEC_VEHICLE))
    if vehicle.length_m >= road.jam_spacing_m:
        raise ScenarioError(
            "vehicle.length_m", f"must be below the jam spacing {road.jam_spacing_m:.2f} m"
        )
    controller = Controller(**s.section(raw.get("controller"), "controller", s.SPEC_CONTROLLER))
    if controller.time_gap_s < top["step_s"]:
        raise ScenarioError(
            "controller.time_gap_s", "must be at least step_s (explicit-step stability)"
        )
    plat_raw = s.mapping(raw.get("platooning"), "platooning")
    if corridor:  # the policy fields are the corridor's (`_policy`); the rest is formation
        plat_raw = {k: v for k, v in plat_raw.items() if k not in s.POLICY_KEYS}
    plat = s.section(plat_raw, "platooning", s.SPEC_PLATOONING)
    plat["max_size"] = int(plat["max_size"])
    plat["follower_steady_state"] = FollowerSteadyState(plat["follower_steady_state"])
    model = Model(
        vehicle=vehicle,
        road=road,
        controller=controller,
        platooning=Platooning(**plat),
        fuel=Fuel(**s.section(raw.get("fuel"), "fuel", s.SPEC_FUEL)),
        step_s=top["step_s"],
    )
    return model, r


def _incidents(raw: Any, length_m: float, lanes: int, duration_s: float) -> tuple[Incident, ...]:
    """Slowdowns, each within the road (position, lane) and starting within the run."""
    out = []
    for i, item in enumerate(s.sequence(raw, "incidents")):
        where = f"incidents[{i}]"
        inc = s.section(item, where, s.SPEC_INCIDENT)
        if inc["position_m"] > length_m:
            raise ScenarioError(
                f"{where}.position_m",
                f"must be within the road (<= {length_m:g} m), got {s.excerpt(inc['position_m'])}",
            )
        if inc["start_s"] >= duration_s:
            raise ScenarioError(
                f"{where}.start_s",
                f"must be within the run (< duration_s = {duration_s:g} s), "
                f"got {s.excerpt(inc['start_s'])}",
            )
        if inc["lane"] >= lanes:
            raise ScenarioError(
                f"{where}.lane",
                f"must be < {lanes} (the road's lanes; 0 is the rightmost), "
                f"got {int(inc['lane'])}",
            )
        speed_mps = kmh(inc["speed_kmh"])
        lane = int(inc["lane"])
        out.append(Incident(inc["start_s"], inc["duration_s"], speed_mps, inc["position_m"], lane))
    return tuple(out)


def _fleet(raw: Any, step_s: float) -> Fleet:
    """`fleet`: overrides per class (`human`, `cav`) and per vehicle id (`vehicles`)."""
    raw = s.mapping(raw, "fleet")
    for key in raw:
        if key not in s.FLEET_SECTIONS:
            raise ScenarioError(s.join("fleet", key), "unknown field")
    by_class: dict[VehicleClass, Overrides] = {}
    for name, cls, spec in (
        ("human", VehicleClass.HUMAN, s.SPEC_FLEET_HUMAN),
        ("cav", VehicleClass.CAV, s.SPEC_FLEET_CAV),
    ):
        if raw.get(name) is not None:
            by_class[cls] = _overrides(raw[name], f"fleet.{name}", spec, step_s)
    by_vehicle: dict[int, Overrides] = {}
    for key, item in s.mapping(raw.get("vehicles"), "fleet.vehicles").items():
        where = s.join("fleet.vehicles", key)
        as_number = int(key) if isinstance(key, str) and key.isdecimal() else key
        vid = int(s.number(as_number, where, s.SPEC_VEHICLE_ID))
        if vid in by_vehicle:
            raise ScenarioError(where, f"vehicle {vid} is given twice")
        by_vehicle[vid] = _overrides(item, where, s.SPEC_FLEET_VEHICLE, step_s)
    return Fleet(by_class=by_class, by_vehicle=by_vehicle)


def _overrides(raw: Any, where: str, spec: s.Section, step_s: float) -> Overrides:
    values = s.section(raw, where, spec, given_only=True)
    if values.get("time_gap_s", step_s) < step_s:
        raise ScenarioError(
            f"{where}.time_gap_s", "must be at least step_s (explicit-step stability)"
        )
    return Overrides(**values)


# ---- corridor sections ----------------------------------------------------------------------
def _ramp_name(raw: Mapping[Any, Any], path: str) -> str:
    value = raw.get("name")
    if not isinstance(value, str) or not value:
        raise ScenarioError(f"{path}.name", f"must be a non-empty string, got {s.excerpt(value)}")
    if value in (START, END):
        raise ScenarioError(f"{path}.name", f"{value!r} is reserved")
    return value


def _corridor(raw: Any) -> Corridor:
    """The `corridor` section: links (count and length, or `link_lengths_m`), lanes, ramps."""
    raw = s.mapping(raw, "corridor")
    lists = {k: raw.get(k) for k in ("link_lengths_m", "on_ramps", "off_ramps")}
    base = s.section({k: v for k, v in raw.items() if k not in lists}, "corridor", s.SPEC_CORRIDOR)
    if lists["link_lengths_m"] is not None:
        if "links" in raw or "link_length_m" in raw:
            raise ScenarioError(
                "corridor.link_lengths_m", "give either link_lengths_m or links/link_length_m"
            )
        items = s.sequence(lists["link_lengths_m"], "corridor.link_lengths_m")
        if not items:
            raise ScenarioError("corridor.link_lengths_m", "must not be empty")
        if len(items) > s.MAX_LINKS:
            raise ScenarioError(
                "corridor.link_lengths_m", f"must have at most {s.MAX_LINKS} links"
            )
        lengths = tuple(
            s.number(v, f"corridor.link_lengths_m[{i}]", s.SPEC_LINK_LENGTH)
            for i, v in enumerate(items)
        )
    else:
        lengths = (base["link_length_m"],) * int(base["links"])
    n = len(lengths)
    names: set[str] = set()
    on: list[OnRamp] = []
    for i, item in enumerate(s.sequence(lists["on_ramps"], "corridor.on_ramps")):
        where = f"corridor.on_ramps[{i}]"
        item = s.mapping(item, where)
        name = _ramp_name(item, where)
        r = s.section({k: v for k, v in item.items() if k != "name"}, where, s.SPEC_ON_RAMP)
        link = int(r["link"])
        if link >= n:
            raise ScenarioError(f"{where}.link", f"must be < {n} (the number of links)")
        if link in {o.link for o in on}:
            raise ScenarioError(f"{where}.link", f"link {link} already has an on-ramp")
        if r["length_m"] > lengths[link]:
            raise ScenarioError(f"{where}.length_m", f"must be <= its link's {lengths[link]:g} m")
        if name in names:
            raise ScenarioError(f"{where}.name", f"duplicate ramp name {s.excerpt(name)}")
        names.add(name)
        on.append(OnRamp(name, link, r["length_m"], kmh(r["entry_speed_kmh"])))
    off: list[OffRamp] = []
    for i, item in enumerate(s.sequence(lists["off_ramps"], "corridor.off_ramps")):
        where = f"corridor.off_ramps[{i}]"
        item = s.mapping(item, where)
        name = _ramp_name(item, where)
        r = s.section({k: v for k, v in item.items() if k != "name"}, where, s.SPEC_OFF_RAMP)
        link = int(r["link"])
        if link >= n - 1:
            raise ScenarioError(f"{where}.link", f"must be < {n - 1} (not the last link)")
        if link in {o.link for o in off}:
            raise ScenarioError(f"{where}.link", f"link {link} already has an off-ramp")
        if name in names:
            raise ScenarioError(f"{where}.name", f"duplicate ramp name {s.excerpt(name)}")
        names.add(name)
        off.append(OffRamp(name, link))
    try:
        return Corridor(lengths, int(base["lanes"]), tuple(on), tuple(off))
    except ValueError as exc:  # the geometry's own checks (the rules above should catch all)
        raise ScenarioError("corridor", str(exc)) from None


def _od(raw: Any, corridor: Corridor) -> tuple[OdFlow, ...]:
    items = s.sequence(raw, "demand.od")
    if not items:
        raise ScenarioError("demand.od", "must list at least one origin-destination flow")
    flows: list[OdFlow] = []
    for i, item in enumerate(items):
        where = f"demand.od[{i}]"
        item = s.mapping(item, where)
        ends = {k: item.get(k) for k in ("from", "to")}
        rest = s.section({k: v for k, v in item.items() if k not in ends}, where, s.SPEC_OD)
        origin, destination = ends["from"], ends["to"]
        if not isinstance(origin, str) or origin not in corridor.origins:
            raise ScenarioError(
                f"{where}.from",
                f"must be one of {', '.join(corridor.origins)}, got {s.excerpt(origin)}",
            )
        if not isinstance(destination, str) or destination not in corridor.destinations:
            raise ScenarioError(
                f"{where}.to",
                f"must be one of {', '.join(corridor.destinations)}, got {s.excerpt(destination)}",
            )
        o, d = corridor.origins.index(origin), corridor.destinations.index(destination)
        if not corridor.reachable(o, d):
            raise ScenarioError(f"{where}.to", f"exit {destination!r} is upstream of its origin")
        flows.append(OdFlow(origin, destination, rest["flow_vph"]))
    return tuple(flows)


def _policy(raw: Mapping[Any, Any]) -> PlatoonPolicy:
    """`platooning.configuration`, or `lanes` / `max_size` (a number or "unlimited") /
    `per_link`; default: configuration E."""
    given = {k: raw[k] for k in ("lanes", "per_link") if k in raw}
    p = s.section(given, "platooning", s.SPEC_POLICY)
    explicit = any(k in raw for k in ("lanes", "per_link", "max_size"))
    if "configuration" in raw:
        name = raw["configuration"]
        if not isinstance(name, str) or name not in PAPER_CONFIGURATIONS:
            raise ScenarioError(
                "platooning.configuration",
                f"must be one of {', '.join(PAPER_CONFIGURATIONS)}, got {s.excerpt(name)}",
            )
        if explicit:
            raise ScenarioError(
                "platooning.configuration", "give either configuration or lanes/max_size/per_link"
            )
        return PAPER_CONFIGURATIONS[name]
    if not explicit:
        return PAPER_CONFIGURATIONS["E"]
    size_raw = raw.get("max_size")
    size: int | None = None
    if size_raw != "unlimited":
        spec = s.SPEC_PLATOONING["max_size"]
        assert isinstance(spec, s.Num)
        size = int(s.number(22 if size_raw is None else size_raw, "platooning.max_size", spec))
    return PlatoonPolicy(LanePolicy(p["lanes"]), size, p["per_link"])
