"""Corridor scenario files: YAML in, a validated `CorridorConfig` out, or one `ScenarioError`.

The shared sections (`seed`, `duration_s`, `step_s`, `road` without `length_m`, `vehicle`,
`controller`, `fuel`, and `platooning`'s formation fields) are validated by `platoon.scenario`
exactly as for a single-lane run, so their rules and messages are the same. The corridor adds:
`corridor` (links, lanes, ramps), `demand` (market penetration, arrivals, an OD table in veh/h),
`platooning.configuration` (the paper's A-E or none) or `lanes` / `max_size` / `per_link`, and
`lane_change` (MOBIL). See `scenarios/corridor_small.yaml`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from platoon.corridor import END, START, Corridor, OdFlow, OffRamp, OnRamp
from platoon.lanechange import LaneChange
from platoon.multilane import PAPER_CONFIGURATIONS, CorridorConfig, LanePolicy, PlatoonPolicy
from platoon.params import kmh
from platoon.scenario import SPEC_PLATOONING, Num, ScenarioError, _number, _section, parse
from platoon.sim import SimConfig

_LC = LaneChange()

SPEC_CORRIDOR: dict[str, Any] = {
    "links": Num(6, lo=1, hi=1000, integer=True),
    "link_length_m": Num(500.0, lo=50.0, hi=1.0e5),
    "lanes": Num(3, lo=1, hi=6, integer=True),
}
SPEC_ON_RAMP: dict[str, Any] = {
    "link": Num(0, lo=0, integer=True),
    "length_m": Num(250.0, lo=50.0, hi=1.0e5),
    "entry_speed_kmh": Num(60.0, lo=1.0, hi=200.0),
}
SPEC_OFF_RAMP: dict[str, Any] = {"link": Num(0, lo=0, integer=True)}
SPEC_DEMAND: dict[str, Any] = {
    "cav_share": Num(0.5, lo=0.0, hi=1.0),
    "arrivals": ("poisson", "uniform"),
    "until_s": Num(float("inf"), lo=0.0, above=True, finite=False),
}
SPEC_OD: dict[str, Any] = {"flow_vph": Num(0.0, lo=0.0, hi=20000.0)}
SPEC_POLICY: dict[str, Any] = {
    "lanes": tuple(p.value for p in LanePolicy),
    "per_link": True,
}
SPEC_LANE_CHANGE: dict[str, Any] = {
    "politeness": Num(_LC.politeness, lo=0.0, hi=2.0),
    "threshold_mps2": Num(_LC.threshold_mps2, lo=0.0, hi=5.0),
    "bias_right_mps2": Num(_LC.bias_right_mps2, lo=-5.0, hi=5.0),
    "safe_decel_mps2": Num(_LC.safe_decel_mps2, lo=0.0, hi=9.0, above=True),
    "horizon_s": Num(_LC.horizon_s, lo=0.0, hi=10.0, above=True),
    "min_gap_m": Num(_LC.min_gap_m, lo=0.0, hi=50.0),
    "min_interval_s": Num(_LC.min_interval_s, lo=0.0, hi=600.0),
    "check_interval_s": Num(_LC.check_interval_s, lo=0.0, hi=60.0),
    "exit_lookahead_m_per_lane": Num(_LC.exit_lookahead_m_per_lane, lo=0.0, hi=5000.0),
    "merge_after_m": Num(_LC.merge_after_m, lo=0.0, hi=1000.0),
    "seek_speed_delta_mps": Num(_LC.seek_speed_delta_mps, lo=0.0, hi=20.0),
    "yield_lookback": Num(_LC.yield_lookback, lo=0.0, hi=20.0, integer=True),
}
SECTIONS = (
    "name",
    "description",
    "seed",
    "duration_s",
    "step_s",
    "corridor",
    "road",
    "demand",
    "vehicle",
    "controller",
    "platooning",
    "fuel",
    "lane_change",
)
_SHARED = ("seed", "duration_s", "step_s", "road", "vehicle", "controller", "fuel")


def _mapping(raw: Any, path: str) -> Mapping[str, Any]:
    if raw is None:
        return {}
    if not isinstance(raw, Mapping):
        raise ScenarioError(path, f"must be a mapping, got {type(raw).__name__}")
    return raw


def _list(raw: Any, path: str) -> list[Any]:
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise ScenarioError(path, "must be a list")
    return raw


def _name(raw: Mapping[str, Any], path: str) -> str:
    value = raw.get("name")
    if not isinstance(value, str) or not value:
        raise ScenarioError(f"{path}.name", f"must be a non-empty string, got {value!r}")
    if value in (START, END):
        raise ScenarioError(f"{path}.name", f"{value!r} is reserved")
    return value


def _corridor(raw: Any) -> Corridor:
    """The `corridor` section: links (count and length, or `link_lengths_m`), lanes, ramps."""
    raw = _mapping(raw, "corridor")
    lists = {k: raw.get(k) for k in ("link_lengths_m", "on_ramps", "off_ramps")}
    base = _section({k: v for k, v in raw.items() if k not in lists}, "corridor", SPEC_CORRIDOR)
    if lists["link_lengths_m"] is not None:
        if "links" in raw or "link_length_m" in raw:
            raise ScenarioError(
                "corridor.link_lengths_m", "give either link_lengths_m or links/link_length_m"
            )
        items = _list(lists["link_lengths_m"], "corridor.link_lengths_m")
        if not items:
            raise ScenarioError("corridor.link_lengths_m", "must not be empty")
        spec = Num(500.0, lo=50.0, hi=1.0e5)
        lengths = tuple(
            _number(v, f"corridor.link_lengths_m[{i}]", spec) for i, v in enumerate(items)
        )
    else:
        lengths = (base["link_length_m"],) * int(base["links"])
    n = len(lengths)
    names: set[str] = set()
    on: list[OnRamp] = []
    for i, item in enumerate(_list(lists["on_ramps"], "corridor.on_ramps")):
        where = f"corridor.on_ramps[{i}]"
        item = _mapping(item, where)
        name = _name(item, where)
        r = _section({k: v for k, v in item.items() if k != "name"}, where, SPEC_ON_RAMP)
        link = int(r["link"])
        if link >= n:
            raise ScenarioError(f"{where}.link", f"must be < {n} (the number of links)")
        if link in {o.link for o in on}:
            raise ScenarioError(f"{where}.link", f"link {link} already has an on-ramp")
        if r["length_m"] > lengths[link]:
            raise ScenarioError(f"{where}.length_m", f"must be <= its link's {lengths[link]:g} m")
        if name in names:
            raise ScenarioError(f"{where}.name", f"duplicate ramp name {name!r}")
        names.add(name)
        on.append(OnRamp(name, link, r["length_m"], kmh(r["entry_speed_kmh"])))
    off: list[OffRamp] = []
    for i, item in enumerate(_list(lists["off_ramps"], "corridor.off_ramps")):
        where = f"corridor.off_ramps[{i}]"
        item = _mapping(item, where)
        name = _name(item, where)
        r = _section({k: v for k, v in item.items() if k != "name"}, where, SPEC_OFF_RAMP)
        link = int(r["link"])
        if link >= n - 1:
            raise ScenarioError(f"{where}.link", f"must be < {n - 1} (not the last link)")
        if link in {o.link for o in off}:
            raise ScenarioError(f"{where}.link", f"link {link} already has an off-ramp")
        if name in names:
            raise ScenarioError(f"{where}.name", f"duplicate ramp name {name!r}")
        names.add(name)
        off.append(OffRamp(name, link))
    return Corridor(lengths, int(base["lanes"]), tuple(on), tuple(off))


def _od(raw: Any, corridor: Corridor) -> tuple[OdFlow, ...]:
    items = _list(raw, "demand.od")
    if not items:
        raise ScenarioError("demand.od", "must list at least one origin-destination flow")
    flows: list[OdFlow] = []
    for i, item in enumerate(items):
        where = f"demand.od[{i}]"
        item = _mapping(item, where)
        ends = {k: item.get(k) for k in ("from", "to")}
        rest = _section({k: v for k, v in item.items() if k not in ends}, where, SPEC_OD)
        if ends["from"] not in corridor.origins:
            raise ScenarioError(
                f"{where}.from",
                f"must be one of {', '.join(corridor.origins)}, got {ends['from']!r}",
            )
        if ends["to"] not in corridor.destinations:
            raise ScenarioError(
                f"{where}.to",
                f"must be one of {', '.join(corridor.destinations)}, got {ends['to']!r}",
            )
        o, d = corridor.origins.index(ends["from"]), corridor.destinations.index(ends["to"])
        if not corridor.reachable(o, d):
            raise ScenarioError(f"{where}.to", f"exit {ends['to']!r} is upstream of its origin")
        flows.append(OdFlow(str(ends["from"]), str(ends["to"]), rest["flow_vph"]))
    return tuple(flows)


def _policy(raw: Mapping[str, Any]) -> PlatoonPolicy:
    """`platooning.configuration`, or `lanes` / `max_size` (a number or "unlimited") /
    `per_link`; defaults: configuration E."""
    p = _section({k: raw[k] for k in ("lanes", "per_link") if k in raw}, "platooning", SPEC_POLICY)
    size_raw = raw.get("max_size")
    explicit = any(k in raw for k in ("lanes", "per_link", "max_size"))
    if "configuration" in raw:
        name = raw["configuration"]
        if name not in PAPER_CONFIGURATIONS:
            raise ScenarioError(
                "platooning.configuration",
                f"must be one of {', '.join(PAPER_CONFIGURATIONS)}, got {name!r}",
            )
        if explicit:
            raise ScenarioError(
                "platooning.configuration", "give either configuration or lanes/max_size/per_link"
            )
        return PAPER_CONFIGURATIONS[name]
    if not explicit:
        return PAPER_CONFIGURATIONS["E"]
    if size_raw == "unlimited":
        size: int | None = None
    else:
        size = int(
            _number(
                22 if size_raw is None else size_raw,
                "platooning.max_size",
                SPEC_PLATOONING["max_size"],
            )
        )
    return PlatoonPolicy(LanePolicy(p["lanes"]), size, p["per_link"])


def parse_corridor(raw: Any) -> CorridorConfig:
    """Validate a corridor scenario document (already parsed YAML) and build its configuration."""
    if not isinstance(raw, Mapping):
        raise ScenarioError("scenario", "must be a mapping of sections")
    for key in raw:
        if key not in SECTIONS:
            raise ScenarioError(str(key), "unknown field")
    road = _mapping(raw.get("road"), "road")
    if "length_m" in road:
        raise ScenarioError("road.length_m", "unknown field (the corridor's links set the length)")
    plat = _mapping(raw.get("platooning"), "platooning")
    policy_keys = ("configuration", "lanes", "per_link", "max_size")
    shared: dict[str, Any] = {k: raw[k] for k in _SHARED if k in raw}
    shared["platooning"] = {k: v for k, v in plat.items() if k not in policy_keys}
    for key in ("name", "description"):
        if key in raw and not isinstance(raw[key], str):
            raise ScenarioError(key, f"must be a string, got {raw[key]!r}")
    base = parse(shared)  # seed, duration, step, road, vehicle, controller, formation, fuel
    corridor = _corridor(raw.get("corridor"))
    demand_raw = _mapping(raw.get("demand"), "demand")
    demand = _section({k: v for k, v in demand_raw.items() if k != "od"}, "demand", SPEC_DEMAND)
    od = _od(demand_raw.get("od"), corridor)
    lc_raw = _section(raw.get("lane_change"), "lane_change", SPEC_LANE_CHANGE)
    lc_raw["yield_lookback"] = int(lc_raw["yield_lookback"])
    lane_change = LaneChange(**lc_raw)
    return CorridorConfig(
        model=base.model,
        corridor=corridor,
        od=od,
        cav_share=demand["cav_share"],
        poisson=demand["arrivals"] == "poisson",
        demand_until_s=demand["until_s"],
        duration_s=base.duration_s,
        seed=base.seed,
        policy=_policy(plat),
        lane_change=lane_change,
    )


def _read(path: str | Path) -> Any:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(str(p), f"cannot read: {exc.strerror or exc}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ScenarioError(str(p), f"not valid YAML{where}") from None


def load_corridor(path: str | Path) -> CorridorConfig:
    """Read and validate a corridor scenario file."""
    return parse_corridor(_read(path))


def is_corridor(raw: Any) -> bool:
    """A corridor scenario document (it has a `corridor` section), else a single-lane one."""
    return isinstance(raw, Mapping) and "corridor" in raw


def parse_any(raw: Any) -> SimConfig | CorridorConfig:
    """A single-lane or corridor scenario document, validated."""
    return parse_corridor(raw) if is_corridor(raw) else parse(raw)


def load_any(path: str | Path) -> SimConfig | CorridorConfig:
    """Read and validate a single-lane or corridor scenario file."""
    return parse_any(_read(path))
