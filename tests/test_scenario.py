"""Scenario files: every bad value is refused on one line naming the field, exit code 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from platoon.scenario import load
from platoon.scenario.schema import (
    SPEC_CHANNEL,
    SPEC_CONTROLLER,
    SPEC_DEGRADATION,
    SPEC_DEMAND,
    SPEC_PLATOONING,
    SPEC_PLAUSIBILITY,
    SPEC_RADAR,
    SPEC_ROAD,
    SPEC_SECURITY,
    SPEC_VEHICLE,
)
from tools.cli import main

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ROOT / "scenarios" / "default.yaml"
V2X_SPECS = {
    "channel": SPEC_CHANNEL,
    "radar": SPEC_RADAR,
    "degradation": SPEC_DEGRADATION,
    "plausibility": SPEC_PLAUSIBILITY,
    "security": SPEC_SECURITY,
}

# (field path, bad value): every field of every section, plus cross-field rules.
BAD = [
    *[(("road", k), -1e9) for k in SPEC_ROAD],
    *[(("road", k), "fast") for k in SPEC_ROAD],
    *[(("vehicle", k), -1.0) for k in SPEC_VEHICLE],
    *[(("controller", k), 0.0) for k in SPEC_CONTROLLER],
    *[(("platooning", k), -3) for k in SPEC_PLATOONING],
    *[(("demand", k), -5) for k in SPEC_DEMAND],
    *[((section, k), -1.0) for section, spec in V2X_SPECS.items() for k in spec],
    *[((section, k), "often") for section, spec in V2X_SPECS.items() for k in spec],
    (("demand", "cav_share"), 1.01),
    (("demand", "arrivals"), "sometimes"),
    (("platooning", "max_size"), 2.5),
    (("platooning", "follower_steady_state"), "sometimes"),
    (("fuel", "drag_reduction"), "yes"),
    (("seed",), -1),
    (("seed",), 1.5),
    (("duration_s",), 0),
    (("duration_s",), float("inf")),
    (("step_s",), 2.0),
    (("step_s",), True),
    (("road", "capacity_speed_kmh"), 100.0),  # not below free speed
    (("road", "capacity_speed_kmh"), 40.0),  # below half the free speed: c1 < 0
    (("vehicle", "length_m"), 6.0),  # longer than the jam spacing
    (("vehicle", "throttle"), 1.5),  # more than full throttle
    (("controller", "time_gap_s"), 0.05),
    (("road", "lenght_m"), 3000),  # unknown field (a typo)
    (("platoons",), {}),  # unknown section
    (("road",), [1, 2]),
    (("incidents",), {"start_s": 1}),
    (("incidents", 0, "speed_kmh"), -10),
    (("incidents", 0, "when"), 3),
    (("name",), 12),
]


def with_value(path: tuple[object, ...], value: object) -> dict[str, object]:
    doc = yaml.safe_load(DEFAULT.read_text())
    node = doc
    for key in path[:-1]:
        node = node[key] if isinstance(key, int) else node.setdefault(key, {})
    node[path[-1]] = value
    return doc


def expected_field(path: tuple[object, ...]) -> str:
    out = ""
    for key in path:
        out += f"[{key}]" if isinstance(key, int) else (f".{key}" if out else str(key))
    return out


@pytest.mark.parametrize(
    ("path", "value"), BAD, ids=[f"{'.'.join(map(str, p))}={v!r}" for p, v in BAD]
)
def test_bad_field_is_named_with_exit_code_2(
    path: tuple[object, ...], value: object, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = tmp_path / "bad.yaml"
    scenario.write_text(yaml.safe_dump(with_value(path, value)))
    out = tmp_path / "recordings"
    assert main(["run", str(scenario), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    field = expected_field(path if path[0] != "road" or path[-1] != "lenght_m" else path)
    if path == ("incidents",):
        field = "incidents"
    assert field in err, err
    assert not out.exists() or not any(out.iterdir())  # nothing half-written


def test_van_aerde_c3_rule(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = with_value(("road", "jam_density_vpkmpl"), 60.0)  # k_j v_c^2 / v_f = 4335 veh/h
    doc["road"]["saturation_flow_vphpl"] = 5000.0
    scenario = tmp_path / "bad.yaml"
    scenario.write_text(yaml.safe_dump(doc))
    assert main(["run", str(scenario), "--out", str(tmp_path / "r")]) == 2
    assert (
        "road.saturation_flow_vphpl: must be below k_j v_c^2 / v_f = 4335 veh/h"
        in capsys.readouterr().err
    )


def test_default_scenario_is_valid() -> None:
    config = load(DEFAULT)
    assert config.model.controller.time_gap_s == 0.6
    assert config.model.platooning.max_size == 22


@pytest.mark.parametrize(
    ("text", "needle"), [("road: [unclosed", "not valid YAML"), ("- 1\n- 2\n", "scenario")]
)
def test_unreadable_scenarios(
    text: str, needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = tmp_path / "bad.yaml"
    scenario.write_text(text)
    assert main(["run", str(scenario), "--out", str(tmp_path)]) == 2
    assert needle in capsys.readouterr().err


def test_missing_file_and_bad_arguments(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["run", str(tmp_path / "none.yaml")]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert main(["run", str(DEFAULT), "--duration-s", "-3", "--out", str(tmp_path)]) == 2
    assert "duration_s: must be > 0" in capsys.readouterr().err


def test_command_line_exit_code_and_no_traceback(tmp_path: Path) -> None:
    scenario = tmp_path / "bad.yaml"
    scenario.write_text("demand: {cav_share: 2}\n")
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "run", str(scenario), "--out", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        f"platoon: error: scenario {scenario}: demand.cav_share: must be >= 0 and <= 1, got 2"
    )
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "r").exists()


# ---- one schema for every road ------------------------------------------------------------------
def test_every_scenario_file_loads_as_one_config_type() -> None:
    from platoon.engine.config import SimConfig

    for path in sorted((ROOT / "scenarios").glob("*.yaml")):
        config = load(path)
        assert isinstance(config, SimConfig), path
        single = "corridor" not in yaml.safe_load(path.read_text())
        assert (config.corridor.lanes == 1 and not config.corridor.on_ramps) or not single


def test_a_single_lane_file_is_a_corridor_of_one_lane() -> None:
    from platoon.engine.config import LanePolicy

    config = load(DEFAULT)
    assert config.corridor.link_lengths_m == (2000.0,) and config.corridor.lanes == 1
    assert [(f.origin, f.destination, f.flow_vph) for f in config.od] == [("start", "end", 1800)]
    assert config.policy.lanes is LanePolicy.ALL and not config.policy.per_link
    assert config.incidents[0].position_m == 1200.0 and config.incidents[0].lane == 0


def test_fleet_section() -> None:
    from platoon.engine.config import Overrides
    from platoon.scenario import parse
    from platoon.types import VehicleClass

    doc = with_value(("fleet",), {
        "human": {"mass_kg": 1800.0, "power_kw": 120.0},
        "cav": {"time_gap_s": 0.8, "gain_per_s": 0.7},
        "vehicles": {7: {"time_gap_s": 1.2}, "9": {"mass_kg": 2000}},
    })  # fmt: skip
    fleet = parse(doc).fleet
    assert fleet.by_class[VehicleClass.HUMAN] == Overrides(mass_kg=1800.0, power_kw=120.0)
    assert fleet.overrides_of(7, VehicleClass.CAV) == Overrides(time_gap_s=1.2, gain_per_s=0.7)
    assert fleet.overrides_of(9, VehicleClass.HUMAN).mass_kg == 2000.0
    assert fleet.overrides_of(3, VehicleClass.HUMAN).time_gap_s is None


@pytest.mark.parametrize(
    ("fleet", "field"),
    [
        ({"human": {"time_gap_s": 0.8}}, "fleet.human.time_gap_s"),  # a human has no controller
        ({"cav": {"mass_kg": 50.0}}, "fleet.cav.mass_kg"),
        ({"cav": {"time_gap_s": 9.0}}, "fleet.cav.time_gap_s"),
        ({"cav": {"gain_per_s": 0.0}}, "fleet.cav.gain_per_s"),
        ({"trucks": {}}, "fleet.trucks"),
        ({"vehicles": {0: {"time_gap_s": 1.0}}}, "fleet.vehicles.0"),
        ({"vehicles": {"x": {}}}, "fleet.vehicles.x"),
        ({"vehicles": {7: {"colour": 1}}}, "fleet.vehicles.7.colour"),
        ({"vehicles": {7: {}, "7": {}}}, "fleet.vehicles.7"),
        ({"vehicles": [7]}, "fleet.vehicles"),
    ],
)
def test_bad_fleet_names_the_field(fleet: object, field: str) -> None:
    from platoon.scenario import ScenarioError, parse

    with pytest.raises(ScenarioError) as err:
        parse(with_value(("fleet",), fleet))
    assert err.value.field == field, err.value


def test_incidents_on_a_corridor_name_their_lane() -> None:
    from platoon.scenario import ScenarioError, parse

    doc = yaml.safe_load((ROOT / "scenarios" / "corridor_small.yaml").read_text())
    doc["incidents"] = [{"start_s": 50, "duration_s": 10, "speed_kmh": 0, "position_m": 2900,
                         "lane": 2}]  # fmt: skip
    (incident,) = parse(doc).incidents
    assert (incident.lane, incident.position_m) == (2, 2900.0)
    for key, value, field in [
        ("lane", 3, "incidents[0].lane"),  # 3 lanes: 0..2
        ("position_m", 3001, "incidents[0].position_m"),  # 3 km
        ("start_s", 400, "incidents[0].start_s"),  # the run lasts 400 s
    ]:
        bad = {**doc, "incidents": [{**doc["incidents"][0], key: value}]}
        with pytest.raises(ScenarioError) as err:
            parse(bad)
        assert err.value.field == field
    single = yaml.safe_load(DEFAULT.read_text())
    single["incidents"][0]["lane"] = 1
    with pytest.raises(ScenarioError, match=r"incidents\[0\]\.lane: must be < 1"):
        parse(single)


def test_scenario_errors_are_usage_errors() -> None:
    from platoon.errors import ScenarioError, UsageError

    err = ScenarioError("demand.cav_share", "must be >= 0 and <= 1, got 2")
    assert isinstance(err, UsageError) and err.field == "demand.cav_share"
    assert str(err) == "demand.cav_share: must be >= 0 and <= 1, got 2"


# ---- V2X: channel, radar, degradation (issue 9), plausibility (issue 10) --------------------
def test_v2x_sections_default_to_a_perfect_link() -> None:
    from platoon.behaviour.degradation import Degradation
    from platoon.behaviour.misbehaviour import Plausibility
    from platoon.comms import Channel, Radar
    from platoon.comms.freshness import Freshness
    from platoon.engine import V2x

    v2x = load(DEFAULT).v2x
    assert v2x == V2x(Channel(), Radar(), Degradation(), Plausibility(), Freshness())
    assert v2x.plausibility.enabled  # the misbehaviour checks are on by default
    assert (v2x.channel, v2x.radar, v2x.degradation) == (Channel(), Radar(), Degradation())
    assert v2x.channel.perfect(0.1) and v2x.radar.perfect
    for path in sorted((ROOT / "scenarios").glob("*.yaml")):  # every file loads with them
        assert isinstance(load(path).v2x, V2x), path


def test_v2x_sections_are_read() -> None:
    from platoon.behaviour.degradation import Degradation
    from platoon.behaviour.misbehaviour import Plausibility
    from platoon.comms import Channel, Radar
    from platoon.comms.freshness import Freshness
    from platoon.scenario import parse

    doc = yaml.safe_load(DEFAULT.read_text())
    doc["channel"] = {
        "rate_hz": 5,
        "range_m": float("inf"),
        "latency_s": 0.1,
        "jitter_s": 0.05,
        "loss": 0.2,
        "burst_enter": 0.01,
        "burst_exit": 0.5,
        "burst_loss": 0.9,
    }
    doc["radar"] = {"gap_noise_m": 0.3, "speed_noise_mps": 0.1}
    doc["degradation"] = {"fresh_s": 0.3, "recover_s": 2, "radar_time_gap_s": 1.5}
    doc["plausibility"] = {"radar_position_tolerance_m": 0.3, "distrust_s": 5, "enabled": False}
    v2x = parse(doc).v2x
    assert v2x.channel == Channel(5.0, float("inf"), 0.1, 0.05, 0.2, 0.01, 0.5, 0.9)
    assert v2x.radar == Radar(gap_noise_m=0.3, speed_noise_mps=0.1)
    assert v2x.degradation == Degradation(fresh_s=0.3, recover_s=2.0, radar_time_gap_s=1.5)
    assert v2x.plausibility == Plausibility(
        radar_position_tolerance_m=0.3, distrust_s=5.0, enabled=False
    )
    doc["security"] = {"max_future_s": 0.1, "max_age_s": 1}
    assert parse(doc).v2x.security == Freshness(0.1, 1.0)
    doc["channel"] = {"range_m": 300}  # a partial section: the rest are the defaults
    assert parse(doc).v2x.channel == Channel(range_m=300.0)


@pytest.mark.parametrize(
    ("section", "values", "field"),
    [
        ("channel", {"loss": 1.5}, "channel.loss"),
        ("channel", {"loss": float("nan")}, "channel.loss"),
        ("channel", {"rate_hz": 0.5}, "channel.rate_hz"),
        ("channel", {"rate_hz": 11}, "channel.rate_hz"),
        ("channel", {"range_m": 0}, "channel.range_m"),
        ("channel", {"latency_s": 10.5}, "channel.latency_s"),
        ("channel", {"jitter_s": float("inf")}, "channel.jitter_s"),
        ("channel", {"burst_enter": 1.1}, "channel.burst_enter"),
        ("channel", {"burst_exit": 0}, "channel.burst_exit"),
        ("channel", {"burst_loss": -0.1}, "channel.burst_loss"),
        ("channel", {"loss": "often"}, "channel.loss"),
        ("channel", {"los": 0.5}, "channel.los"),  # an unknown key (a typo)
        ("channel", [0.5], "channel"),
        ("radar", {"gap_noise_m": 11}, "radar.gap_noise_m"),
        ("radar", {"speed_noise_mps": -1}, "radar.speed_noise_mps"),
        ("radar", {"noise": 1}, "radar.noise"),
        ("degradation", {"fresh_s": 0}, "degradation.fresh_s"),
        ("degradation", {"fresh_s": 5.5}, "degradation.fresh_s"),
        ("degradation", {"recover_s": 61}, "degradation.recover_s"),
        ("degradation", {"radar_time_gap_s": 0.05}, "degradation.radar_time_gap_s"),
        ("degradation", {"stale_s": 1}, "degradation.stale_s"),
        ("plausibility", {"distrust_s": 0}, "plausibility.distrust_s"),
        ("plausibility", {"clock_tolerance_s": 6}, "plausibility.clock_tolerance_s"),
        ("plausibility", {"enabled": "yes"}, "plausibility.enabled"),
        ("plausibility", {"tolerance_m": 1}, "plausibility.tolerance_m"),
    ],
)
def test_bad_v2x_values_name_the_field(section: str, values: object, field: str) -> None:
    from platoon.scenario import ScenarioError, parse

    with pytest.raises(ScenarioError) as err:
        parse(with_value((section,), values))
    assert err.value.field == field, err.value
    assert str(err.value).startswith(f"{field}: ") and "\n" not in str(err.value)


def test_v2x_bounds_are_inclusive_where_the_spec_says() -> None:
    from platoon.scenario import parse

    edges = [("channel", {"loss": 1, "rate_hz": 10, "burst_exit": 1, "latency_s": 0}),
             ("channel", {"rate_hz": 1, "burst_enter": 1, "burst_loss": 0}),
             ("radar", {"gap_noise_m": 10, "speed_noise_mps": 0}),
             ("degradation", {"fresh_s": 5, "recover_s": 0, "radar_time_gap_s": 0.1}),
             ("plausibility", {"clock_tolerance_s": 5, "distrust_s": 3600})]  # fmt: skip
    for section, values in edges:
        got = getattr(parse(with_value((section,), values)).v2x, section)
        assert {k: getattr(got, k) for k in values} == values, (section, got)
