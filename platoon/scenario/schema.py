"""The scenario schema: every field with its type, range and default, and the validators that
turn a section of parsed YAML into checked values or one `ScenarioError` naming the field.

Units are in the field names (`_m`, `_s`, `_kmh`, `_vph`, `_vphpl`, `_vpkmpl`, `_kg`, `_kw`,
`_mps2`, `_per_s`) and are the ones people write; `platoon.scenario.load` converts to SI.
Unknown keys are errors, so a typo never silently falls back to a default. Messages quote at
most `EXCERPT_CHARS` of a value, never a full repr of something huge.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from platoon.behaviour.controller import CONTROLLERS
from platoon.behaviour.degradation import Degradation
from platoon.behaviour.lanechange import LANE_CHANGE_MODELS, MERGE_MODELS
from platoon.behaviour.lanechange.base import CAV_LANES, LaneChange
from platoon.behaviour.misbehaviour import Plausibility
from platoon.comms.channel import Channel
from platoon.comms.freshness import MAX_AGE_S, MAX_FUTURE_S
from platoon.comms.radar import Radar
from platoon.engine.config import LanePolicy
from platoon.errors import ScenarioError
from platoon.model.params import Controller, FollowerSteadyState, Platooning, Road, Vehicle

EXCERPT_CHARS = 60  #: longest quote of a value in an error message
VEHICLE_ID_MAX = 2**32 - 1  #: vehicle ids are uint32 on the wire; 0 means "no vehicle"
MAX_LINKS = 1000


@dataclass(frozen=True)
class Num:
    """A number: bounds (inclusive unless `above`), default, whole or not, finite or not."""

    default: float
    lo: float = -math.inf
    hi: float = math.inf
    above: bool = False  #: strictly greater than lo
    integer: bool = False
    finite: bool = True  #: refuse inf

    def holds(self, value: float) -> bool:
        """`value` is within the range (and finite unless inf is allowed)."""
        if math.isnan(value) or (self.finite and math.isinf(value)):
            return False
        return not ((self.above and value <= self.lo) or value < self.lo or value > self.hi)

    def bounds(self) -> str:
        """The range as the messages say it: ">= 0 and <= 1"."""
        low = f"> {self.lo:g}" if self.above else f">= {self.lo:g}"
        return low if self.hi == math.inf else f"{low} and <= {self.hi:g}"


@dataclass(frozen=True)
class Choice:
    """One of a few strings; the first is the default."""

    values: tuple[str, ...]


@dataclass(frozen=True)
class Flag:
    """true or false."""

    default: bool


def named(default: str, names: Iterable[str]) -> Choice:
    """A choice among registered names (a registry's keys), `default` first."""
    return Choice((default, *(n for n in names if n != default)))


Spec = Num | Choice | Flag
Section = Mapping[str, Spec]


def excerpt(value: Any, limit: int = EXCERPT_CHARS) -> str:
    """A repr of `value` cut to about `limit` characters, built without the full repr (which
    for a huge or alias-shared document could take minutes or all memory)."""
    out: list[str] = []
    _excerpt(value, out, [limit])
    text = "".join(out)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _excerpt(value: Any, out: list[str], budget: list[int]) -> None:
    if budget[0] <= 0:
        return
    if isinstance(value, list | tuple | dict | set):
        brackets = (
            "{}" if isinstance(value, dict | set) else "()" if isinstance(value, tuple) else "[]"
        )
        out.append(brackets[0])
        budget[0] -= 1
        items = value.items() if isinstance(value, dict) else value
        for k, item in enumerate(items):
            if budget[0] <= 0:
                out.append("...")
                return
            if k:
                out.append(", ")
                budget[0] -= 2
            if isinstance(value, dict):
                _excerpt(item[0], out, budget)
                out.append(": ")
                budget[0] -= 2
                _excerpt(item[1], out, budget)
            else:
                _excerpt(item, out, budget)
        out.append(brackets[1])
        budget[0] -= 1
        return
    if isinstance(value, str | bytes) and len(value) > budget[0]:
        value = value[: budget[0]]
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 64:
        text = f"<a {value.bit_length()}-bit integer>"  # repr could take long (or refuse)
    elif isinstance(value, bool | int | float | str | bytes | None):
        text = repr(value)
    else:
        text = f"<{type(value).__name__}>"
    out.append(text)
    budget[0] -= len(text)


def key_name(key: Any) -> str:
    """A mapping key as it appears in a field path: as written if short and printable, else
    quoted (bounded, newlines escaped)."""
    plain = isinstance(key, str) and 0 < len(key) <= EXCERPT_CHARS and key.isprintable()
    return key if plain else excerpt(key)


def join(path: str, key: Any) -> str:
    """`path.key` (or `key` at the top)."""
    return f"{path}.{key_name(key)}" if path else key_name(key)


def number(value: Any, path: str, spec: Num) -> float:
    """A number within `spec`'s range."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(path, f"must be a number, got {excerpt(value)}")
    if spec.integer and isinstance(value, float) and not value.is_integer():
        raise ScenarioError(path, f"must be a whole number, got {excerpt(value)}")
    try:
        v = float(value)
    except OverflowError:  # an integer beyond a float's range
        raise ScenarioError(path, f"must be {spec.bounds()}, got {excerpt(value)}") from None
    if math.isnan(v) or (spec.finite and math.isinf(v)):
        raise ScenarioError(path, f"must be finite, got {excerpt(value)}")
    if not spec.holds(v):
        raise ScenarioError(path, f"must be {spec.bounds()}, got {excerpt(value)}")
    return v


def mapping(raw: Any, path: str) -> Mapping[Any, Any]:
    """A mapping (None: empty)."""
    if raw is None:
        return {}
    if not isinstance(raw, Mapping):
        raise ScenarioError(path, f"must be a mapping, got {type(raw).__name__}")
    return raw


def sequence(raw: Any, path: str) -> list[Any]:
    """A list (None: empty)."""
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise ScenarioError(path, "must be a list")
    return raw


def num(spec: Spec) -> Num:
    """`spec` as a number field (for callers that know it is one)."""
    if not isinstance(spec, Num):
        raise TypeError(f"not a number field: {spec}")
    return spec


def section(raw: Any, path: str, spec: Section, *, given_only: bool = False) -> dict[str, Any]:
    """Validate one mapping against `spec`; every field (defaults filled in), or with
    `given_only` only those present."""
    raw = mapping(raw, path)
    for key in raw:
        if key not in spec:
            raise ScenarioError(join(path, key), "unknown field")
    out: dict[str, Any] = {}
    for key, kind in spec.items():
        where = join(path, key)
        value = raw.get(key)
        if value is None and given_only:
            continue
        if isinstance(kind, Num):
            out[key] = kind.default if value is None else number(value, where, kind)
        elif isinstance(kind, Flag):
            if value is not None and not isinstance(value, bool):
                raise ScenarioError(where, f"must be true or false, got {excerpt(value)}")
            out[key] = kind.default if value is None else value
        else:
            if value is not None and (not isinstance(value, str) or value not in kind.values):
                raise ScenarioError(
                    where, f"must be one of {', '.join(kind.values)}, got {excerpt(value)}"
                )
            out[key] = kind.values[0] if value is None else value
    return out


def text(raw: Mapping[Any, Any], key: str) -> str | None:
    """An optional free-text field (`name`, `description`)."""
    value = raw.get(key)
    if key in raw and not isinstance(value, str):
        raise ScenarioError(key, f"must be a string, got {excerpt(value)}")
    return value


# ---- the sections ---------------------------------------------------------------------------
_V = Vehicle()
_R = Road()
_C = Controller()
_P = Platooning()
_LC = LaneChange()
_CH, _RA, _DG, _PL = Channel(), Radar(), Degradation(), Plausibility()

SPEC_TOP: dict[str, Spec] = {
    "seed": Num(1, lo=0, hi=2**32 - 1, integer=True),
    "duration_s": Num(600.0, lo=0, hi=7 * 86400, above=True),
    "step_s": Num(0.1, lo=0.0, hi=1.0, above=True),
}
SPEC_ROAD: dict[str, Spec] = {  # per lane; length_m only in a single-lane file
    "length_m": Num(3000.0, lo=10.0, hi=1.0e7),
    "free_speed_kmh": Num(100.0, lo=1.0, hi=200.0),
    "capacity_speed_kmh": Num(85.0, lo=0.5, hi=200.0),
    "saturation_flow_vphpl": Num(2480.0, lo=100.0, hi=10000.0),
    "jam_density_vpkmpl": Num(180.0, lo=50.0, hi=400.0),
    "grade": Num(0.0, lo=-0.15, hi=0.15),
    "friction_coefficient": Num(_R.friction_coefficient, lo=0.05, hi=1.5),
    "rolling_c0": Num(_R.rolling_c0, lo=0.0, hi=5.0),
}
SPEC_DEMAND: dict[str, Spec] = {  # a single-lane file's
    "flow_vph": Num(1800.0, lo=0.0, hi=20000.0),
    "cav_share": Num(0.5, lo=0.0, hi=1.0),
    "arrivals": Choice(("poisson", "uniform")),
    "until_s": Num(math.inf, lo=0.0, above=True, finite=False),
}
SPEC_VEHICLE: dict[str, Spec] = {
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
    "actuator_lag_s": Num(_V.actuator_lag_s, lo=0.0, hi=2.0),
    "actuator_delay_s": Num(_V.actuator_delay_s, lo=0.0, hi=1.0),
}
SPEC_CONTROLLER: dict[str, Spec] = {
    "time_gap_s": Num(_C.time_gap_s, lo=0.1, hi=5.0),
    "gain_per_s": Num(_C.gain_per_s, lo=0.0, hi=10.0, above=True),
    "law": named(_C.law, CONTROLLERS),
}
SPEC_PLATOONING: dict[str, Spec] = {  # formation; a corridor file adds the policy fields
    "max_size": Num(_P.max_size, lo=1, hi=1000, integer=True),
    "catchup_speed_factor": Num(_P.catchup_speed_factor, lo=1.0, hi=1.5),
    "catchup_max_s": Num(_P.catchup_max_s, lo=0.0, hi=600.0, above=True),
    "join_range_m": Num(_P.join_range_m, lo=0.0, hi=2000.0, above=True),
    "join_tolerance_m": Num(_P.join_tolerance_m, lo=0.0, hi=50.0, above=True),
    "join_reach_check": Flag(_P.join_reach_check),
    "join_retry_s": Num(_P.join_retry_s, lo=0.0, finite=False),  #: .inf: never again
    "follower_steady_state": Choice(tuple(mode.value for mode in FollowerSteadyState)),
}
SPEC_FUEL: dict[str, Spec] = {"drag_reduction": Flag(False)}
SPEC_INCIDENT: dict[str, Spec] = {
    "start_s": Num(0.0, lo=0.0),
    "duration_s": Num(10.0, lo=0.0, above=True),
    "speed_kmh": Num(0.0, lo=0.0, hi=200.0),
    "position_m": Num(0.0, lo=0.0),
    "lane": Num(0, lo=0, hi=5, integer=True),  #: 0 = rightmost; checked against the lanes
}
SPEC_FLEET_HUMAN: dict[str, Spec] = {
    k: SPEC_VEHICLE[k] for k in ("mass_kg", "power_kw", "actuator_lag_s", "actuator_delay_s")
}
SPEC_FLEET_CAV: dict[str, Spec] = {
    **SPEC_FLEET_HUMAN,
    **{k: SPEC_CONTROLLER[k] for k in ("time_gap_s", "gain_per_s")},
}
SPEC_FLEET_VEHICLE = SPEC_FLEET_CAV
FLEET_SECTIONS = ("human", "cav", "vehicles")
SPEC_VEHICLE_ID = Num(1, lo=1, hi=VEHICLE_ID_MAX, integer=True)

# ---- corridor files -------------------------------------------------------------------------
SPEC_CORRIDOR: dict[str, Spec] = {
    "links": Num(6, lo=1, hi=MAX_LINKS, integer=True),
    "link_length_m": Num(500.0, lo=50.0, hi=1.0e5),
    "lanes": Num(3, lo=1, hi=6, integer=True),
}
SPEC_LINK_LENGTH = Num(500.0, lo=50.0, hi=1.0e5)
SPEC_ON_RAMP: dict[str, Spec] = {
    "link": Num(0, lo=0, integer=True),
    "length_m": Num(250.0, lo=50.0, hi=1.0e5),
    "entry_speed_kmh": Num(60.0, lo=1.0, hi=200.0),
}
SPEC_OFF_RAMP: dict[str, Spec] = {"link": Num(0, lo=0, integer=True)}
SPEC_CORRIDOR_DEMAND: dict[str, Spec] = {
    k: SPEC_DEMAND[k] for k in ("cav_share", "arrivals", "until_s")
}
SPEC_OD: dict[str, Spec] = {"flow_vph": Num(0.0, lo=0.0, hi=20000.0)}
SPEC_POLICY: dict[str, Spec] = {
    "lanes": Choice(tuple(p.value for p in LanePolicy)),
    "per_link": Flag(True),
}
POLICY_KEYS = ("configuration", "lanes", "per_link", "max_size")
SPEC_LANE_CHANGE: dict[str, Spec] = {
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
    "model": named(_LC.model, LANE_CHANGE_MODELS),
    "merging": named(_LC.merging, MERGE_MODELS),
    "cav_lanes": named(_LC.cav_lanes, CAV_LANES),
    "platooning_lane_bias_mps2": Num(_LC.platooning_lane_bias_mps2, lo=-5.0, hi=5.0),
}

# ---- V2X: the radio, the radar, degradation, plausibility (platoon.comms, platoon.behaviour) ---
SPEC_CHANNEL: dict[str, Spec] = {
    "rate_hz": Num(_CH.rate_hz, lo=1.0, hi=10.0),
    "range_m": Num(_CH.range_m, lo=0.0, above=True, finite=False),
    "latency_s": Num(_CH.latency_s, lo=0.0, hi=10.0),
    "jitter_s": Num(_CH.jitter_s, lo=0.0, hi=10.0),
    "loss": Num(_CH.loss, lo=0.0, hi=1.0),
    "burst_enter": Num(_CH.burst_enter, lo=0.0, hi=1.0),
    "burst_exit": Num(_CH.burst_exit, lo=0.0, hi=1.0, above=True),
    "burst_loss": Num(_CH.burst_loss, lo=0.0, hi=1.0),
}
SPEC_RADAR: dict[str, Spec] = {
    "gap_noise_m": Num(_RA.gap_noise_m, lo=0.0, hi=10.0),
    "speed_noise_mps": Num(_RA.speed_noise_mps, lo=0.0, hi=10.0),
}
SPEC_DEGRADATION: dict[str, Spec] = {
    "fresh_s": Num(_DG.fresh_s, lo=0.0, hi=5.0, above=True),
    "recover_s": Num(_DG.recover_s, lo=0.0, hi=60.0),
    "radar_time_gap_s": Num(_DG.radar_time_gap_s, lo=0.1, hi=5.0),
}
SPEC_PLAUSIBILITY: dict[str, Spec] = {  # platoon.behaviour.misbehaviour
    "position_tolerance_m": Num(_PL.position_tolerance_m, lo=0.0, hi=100.0),
    "speed_tolerance_mps": Num(_PL.speed_tolerance_mps, lo=0.0, hi=50.0),
    "accel_tolerance_mps2": Num(_PL.accel_tolerance_mps2, lo=0.0, hi=20.0),
    "max_speed_margin_mps": Num(_PL.max_speed_margin_mps, lo=0.0, hi=50.0),
    "radar_position_tolerance_m": Num(_PL.radar_position_tolerance_m, lo=0.0, hi=100.0),
    "radar_speed_tolerance_mps": Num(_PL.radar_speed_tolerance_mps, lo=0.0, hi=50.0),
    "clock_tolerance_s": Num(_PL.clock_tolerance_s, lo=0.0, hi=5.0),
    "distrust_s": Num(_PL.distrust_s, lo=0.0, hi=3600.0, above=True),
    "enabled": Flag(_PL.enabled),
}

SPEC_SECURITY: dict[str, Spec] = {  # platoon.comms.freshness
    "max_future_s": Num(MAX_FUTURE_S, lo=0.0, hi=3600.0),
    "max_age_s": Num(MAX_AGE_S, lo=0.0, hi=3600.0, above=True),
}

#: The top-level keys of each form (a corridor file has `corridor` or `demand.od`).
SHARED_SECTIONS = (
    "name",
    "description",
    *SPEC_TOP,
    "road",
    "demand",
    "vehicle",
    "controller",
    "platooning",
    "fuel",
    "incidents",
    "fleet",
    "channel",
    "radar",
    "degradation",
    "plausibility",
    "security",
)
SINGLE_LANE_SECTIONS = SHARED_SECTIONS
CORRIDOR_SECTIONS = (*SHARED_SECTIONS, "corridor", "lane_change")
