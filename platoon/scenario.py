"""Scenario files: YAML in, a validated `SimConfig` out, or one `ScenarioError` naming the field.

Units at this edge are the ones people write (km/h, veh/h, veh/km); everything past `load` is SI.
Unknown keys are errors too, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import yaml

from platoon.params import (
    Controller,
    FollowerSteadyState,
    Fuel,
    Model,
    Platooning,
    Road,
    Vehicle,
    kmh,
)
from platoon.sim import Demand, Incident, SimConfig


class ScenarioError(ValueError):
    """A scenario value is missing, of the wrong type, or out of range; `str()` is one line."""

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f"{field}: {problem}")
        self.field = field


@dataclass(frozen=True)
class Num:
    """A number field with its bounds (inclusive unless `above`), default and unit."""

    default: float
    lo: float = -math.inf
    hi: float = math.inf
    above: bool = False  #: strictly greater than lo
    integer: bool = False
    finite: bool = True  #: refuse inf


def _number(value: Any, path: str, spec: Num) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(path, f"must be a number, got {value!r}")
    if spec.integer and not float(value).is_integer():
        raise ScenarioError(path, f"must be a whole number, got {value!r}")
    v = float(value)
    if math.isnan(v) or (spec.finite and math.isinf(v)):
        raise ScenarioError(path, f"must be finite, got {value!r}")
    if (spec.above and v <= spec.lo) or v < spec.lo or v > spec.hi:
        low = f"> {spec.lo:g}" if spec.above else f">= {spec.lo:g}"
        bound = low if spec.hi == math.inf else f"{low} and <= {spec.hi:g}"
        raise ScenarioError(path, f"must be {bound}, got {value!r}")
    return v


def _section(raw: Any, path: str, spec: Mapping[str, Any]) -> dict[str, Any]:
    """Validate one mapping against `spec` (field -> Num | tuple of allowed strings | bool)."""
    if raw is None:
        raw = {}
    if not isinstance(raw, Mapping):
        raise ScenarioError(path, f"must be a mapping, got {type(raw).__name__}")
    for key in raw:
        if key not in spec:
            raise ScenarioError(f"{path}.{key}" if path else str(key), "unknown field")
    out: dict[str, Any] = {}
    for key, kind in spec.items():
        where = f"{path}.{key}" if path else key
        value = raw.get(key)
        if isinstance(kind, Num):
            out[key] = kind.default if value is None else _number(value, where, kind)
        elif isinstance(kind, bool):
            if value is None:
                out[key] = kind
            elif not isinstance(value, bool):
                raise ScenarioError(where, f"must be true or false, got {value!r}")
            else:
                out[key] = value
        else:  # a tuple of allowed strings, the first is the default
            if value is None:
                out[key] = kind[0]
            elif value not in kind:
                raise ScenarioError(where, f"must be one of {', '.join(kind)}, got {value!r}")
            else:
                out[key] = value
    return out


_V = Vehicle()
_R = Road()
_C = Controller()
_P = Platooning()

SPEC_TOP: dict[str, Any] = {
    "seed": Num(1, lo=0, hi=2**32 - 1, integer=True),
    "duration_s": Num(600.0, lo=0, hi=7 * 86400, above=True),
    "step_s": Num(0.1, lo=0.0, hi=1.0, above=True),
}
SPEC_ROAD: dict[str, Any] = {
    "length_m": Num(3000.0, lo=10.0, hi=1.0e7),
    "free_speed_kmh": Num(100.0, lo=1.0, hi=200.0),
    "capacity_speed_kmh": Num(85.0, lo=0.5, hi=200.0),
    "saturation_flow_vphpl": Num(2480.0, lo=100.0, hi=10000.0),
    "jam_density_vpkmpl": Num(180.0, lo=50.0, hi=400.0),
    "grade": Num(0.0, lo=-0.15, hi=0.15),
    "friction_coefficient": Num(_R.friction_coefficient, lo=0.05, hi=1.5),
    "rolling_c0": Num(_R.rolling_c0, lo=0.0, hi=5.0),
}
SPEC_DEMAND: dict[str, Any] = {
    "flow_vph": Num(1800.0, lo=0.0, hi=20000.0),
    "cav_share": Num(0.5, lo=0.0, hi=1.0),
    "arrivals": ("poisson", "uniform"),
    "until_s": Num(float("inf"), lo=0.0, above=True, finite=False),
}
SPEC_VEHICLE: dict[str, Any] = {
    "mass_kg": Num(_V.mass_kg, lo=100.0, hi=60000.0),
    "power_kw": Num(_V.power_kw, lo=1.0, hi=2000.0),
    "driveline_efficiency": Num(_V.driveline_efficiency, lo=0.0, hi=1.0, above=True),
    "tractive_axle_share": Num(_V.tractive_axle_share, lo=0.0, hi=1.0, above=True),
    "braking_efficiency": Num(_V.braking_efficiency, lo=0.0, hi=1.0, above=True),
    "drag_coefficient": Num(_V.drag_coefficient, lo=0.0, hi=2.0, above=True),
    "frontal_area_m2": Num(_V.frontal_area_m2, lo=0.0, hi=20.0, above=True),
    "length_m": Num(_V.length_m, lo=1.0, hi=30.0),
    "desired_decel_mps2": Num(_V.desired_decel_mps2, lo=0.0, hi=9.0, above=True),
    "throttle": Num(_V.throttle, lo=0.0, hi=1.0, above=True),
}
SPEC_CONTROLLER: dict[str, Any] = {
    "time_gap_s": Num(_C.time_gap_s, lo=0.1, hi=5.0),
    "gain_per_s": Num(_C.gain_per_s, lo=0.0, hi=10.0, above=True),
}
SPEC_PLATOONING: dict[str, Any] = {
    "max_size": Num(_P.max_size, lo=1, hi=1000, integer=True),
    "catchup_speed_factor": Num(_P.catchup_speed_factor, lo=1.0, hi=1.5),
    "catchup_max_s": Num(_P.catchup_max_s, lo=0.0, hi=600.0, above=True),
    "join_range_m": Num(_P.join_range_m, lo=0.0, hi=2000.0, above=True),
    "join_tolerance_m": Num(_P.join_tolerance_m, lo=0.0, hi=50.0, above=True),
    "follower_steady_state": tuple(mode.value for mode in FollowerSteadyState),
}
SPEC_FUEL: dict[str, Any] = {"drag_reduction": False}
SPEC_INCIDENT: dict[str, Any] = {
    "start_s": Num(0.0, lo=0.0),
    "duration_s": Num(10.0, lo=0.0, above=True),
    "speed_kmh": Num(0.0, lo=0.0, hi=200.0),
    "position_m": Num(0.0, lo=0.0),
}
SECTIONS = (
    "name",
    "description",
    "road",
    "demand",
    "vehicle",
    "controller",
    "platooning",
    "fuel",
    "incidents",
    *SPEC_TOP,
)


def parse(raw: Any) -> SimConfig:
    """Validate a scenario document (already parsed YAML) and build the run's configuration."""
    if not isinstance(raw, Mapping):
        raise ScenarioError("scenario", "must be a mapping of sections")
    for key in raw:
        if key not in SECTIONS:
            raise ScenarioError(str(key), "unknown field")
    for key in ("name", "description"):
        if key in raw and not isinstance(raw[key], str):
            raise ScenarioError(key, f"must be a string, got {raw[key]!r}")
    top = _section({k: raw[k] for k in SPEC_TOP if k in raw}, "", SPEC_TOP)
    road_raw = _section(raw.get("road"), "road", SPEC_ROAD)
    if road_raw["capacity_speed_kmh"] >= road_raw["free_speed_kmh"]:
        raise ScenarioError("road.capacity_speed_kmh", "must be below road.free_speed_kmh")
    road = Road(
        free_speed_mps=kmh(road_raw["free_speed_kmh"]),
        capacity_speed_mps=kmh(road_raw["capacity_speed_kmh"]),
        saturation_flow_vps=road_raw["saturation_flow_vphpl"] / 3600.0,
        jam_density_vpm=road_raw["jam_density_vpkmpl"] / 1000.0,
        grade=road_raw["grade"],
        friction_coefficient=road_raw["friction_coefficient"],
        rolling_c0=road_raw["rolling_c0"],
    )
    vf, vc, kj, qc = (
        road.free_speed_mps,
        road.capacity_speed_mps,
        road.jam_density_vpm,
        road.saturation_flow_vps,
    )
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
    vehicle = replace(_V, **_section(raw.get("vehicle"), "vehicle", SPEC_VEHICLE))
    if vehicle.length_m >= road.jam_spacing_m:
        raise ScenarioError(
            "vehicle.length_m", f"must be below the jam spacing {road.jam_spacing_m:.2f} m"
        )
    controller = Controller(**_section(raw.get("controller"), "controller", SPEC_CONTROLLER))
    if controller.time_gap_s < top["step_s"]:
        raise ScenarioError(
            "controller.time_gap_s", "must be at least step_s (explicit-step stability)"
        )
    plat = _section(raw.get("platooning"), "platooning", SPEC_PLATOONING)
    plat["max_size"] = int(plat["max_size"])
    plat["follower_steady_state"] = FollowerSteadyState(plat["follower_steady_state"])
    fuel = Fuel(**_section(raw.get("fuel"), "fuel", SPEC_FUEL))
    demand_raw = _section(raw.get("demand"), "demand", SPEC_DEMAND)
    demand = Demand(
        flow_vph=demand_raw["flow_vph"],
        cav_share=demand_raw["cav_share"],
        poisson=demand_raw["arrivals"] == "poisson",
        until_s=demand_raw["until_s"],
    )
    incidents_raw = raw.get("incidents") or []
    if not isinstance(incidents_raw, list):
        raise ScenarioError("incidents", "must be a list")
    incidents = []
    for i, item in enumerate(incidents_raw):
        inc = _section(item, f"incidents[{i}]", SPEC_INCIDENT)
        incidents.append(
            Incident(inc["start_s"], inc["duration_s"], kmh(inc["speed_kmh"]), inc["position_m"])
        )
    model = Model(
        vehicle=vehicle,
        road=road,
        controller=controller,
        platooning=Platooning(**plat),
        fuel=fuel,
        step_s=top["step_s"],
    )
    return SimConfig(
        model=model,
        road_length_m=road_raw["length_m"],
        duration_s=top["duration_s"],
        demand=demand,
        incidents=tuple(incidents),
        seed=int(top["seed"]),
    )


def load(path: str | Path) -> SimConfig:
    """Read and validate a scenario file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(str(p), f"cannot read: {exc.strerror or exc}") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ScenarioError(str(p), f"not valid YAML{where}") from None
    return parse(raw)
