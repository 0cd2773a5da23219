"""Robust edges of scenario files (issue 13): hostile or silly files get one line and exit 2,
fast; the sanity budget refuses runs that would take hours or fill the disk; a fuzz test."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from platoon.errors import RunTooLargeError, ScenarioError, UsageError
from platoon.scenario import load, parse, parse_text
from platoon.scenario.budget import check, estimate
from platoon.scenario.document import MAX_BYTES
from platoon.scenario.schema import EXCERPT_CHARS, excerpt
from tools.cli import main

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = (ROOT / "scenarios" / "default.yaml").read_text()


def alias_bomb(levels: int = 10) -> str:
    """The billion laughs: 9^10 values from ten lines (9 aliases a level)."""
    text = 'duration_s: [&a ["x","x","x","x","x","x","x","x","x"]'
    previous = "a"
    for name in "bcdefghijklmn"[: levels - 1]:
        text += f", &{name} [" + ",".join([f"*{previous}"] * 9) + "]"
        previous = name
    return text + "]\n"


CASES: list[tuple[str, bytes | str, str]] = [
    ("binary file", bytes(range(256)) * 4, "not a text file"),
    ("Latin-1 file", "name: caf\xe9\n".encode("latin-1"), "not UTF-8 text (byte 0xe9"),
    ("100,000-deep nesting", "[" * 100_000 + "]" * 100_000, "nested deeper than"),
    ("100,000-deep mappings", "a: {" * 100_000 + "}" * 100_000, "nested deeper than"),
    ("alias bomb", alias_bomb(), "aliases expanded"),
    ("many aliases", "a: &a 1\nb: [" + ",".join(["*a"] * 500) + "]\n", "more than 100 aliases"),
    ("too large", "# " + "x" * MAX_BYTES + "\n", "too large"),
    ("duplicate keys", DEFAULT + "seed: 2\n", "seed: duplicate key (lines 6 and 33)"),
    ("duplicate nested keys", "road: {length_m: 1, length_m: 2}\n", "road.length_m: duplicate"),
    ("a 5,000-digit integer", "seed: " + "9" * 5000 + "\n", "not valid YAML"),
    ("a python tag", "seed: !!python/object:os.system {}\n", "not valid YAML"),
    ("two documents", "seed: 1\n---\nseed: 2\n", "not valid YAML"),
    ("an empty file", "", "scenario: must be a mapping of sections"),
    ("a list", "- 1\n- 2\n", "scenario: must be a mapping of sections"),
    (
        "a corridor without demand",
        "corridor: {lanes: 2}\ncontroller: {time_gap_s: 0.6}\n",
        "demand.od: must list at least one origin-destination flow",
    ),
    ("duration 1e-9", DEFAULT.replace("duration_s: 200", "duration_s: 1.0e-9"), "one step"),
    (
        "incident at 1e9 m",
        DEFAULT.replace("position_m: 1200", "position_m: 1000000000"),
        "incidents[0].position_m: must be within the road (<= 2000 m)",
    ),
    (
        "incident at 1e9 s",
        DEFAULT.replace("start_s: 60", "start_s: 1000000000"),
        "incidents[0].start_s: must be within the run (< duration_s = 200 s)",
    ),
    (
        "a huge value in a message",
        "name: [" + ",".join(["'" + "y" * 1000 + "'"] * 100) + "]\n",
        "name: must be a string, got ['yyy",
    ),
    (
        "step 1e-6",
        DEFAULT.replace("step_s: 0.1", "step_s: 0.000001"),
        "the run is too large: about 2e+08 steps",
    ),
    (
        "20,000 veh/h for 7 days",
        DEFAULT.replace("duration_s: 200", "duration_s: 604800")
        .replace("flow_vph: 1800", "flow_vph: 20000")
        .replace("until_s: 80", "until_s: 604800"),
        "the run is too large",
    ),
]


@pytest.mark.parametrize(("name", "content", "needle"), CASES, ids=[c[0] for c in CASES])
def test_hostile_scenarios_get_one_line_and_exit_2(
    name: str,
    content: bytes | str,
    needle: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    path = tmp_path / "s.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    out = tmp_path / "runs"
    started = time.perf_counter()
    code = main(["run", str(path), "--mode", "embedded", "--out", str(out), "--no-render"])
    elapsed = time.perf_counter() - started
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("platoon: error: ") and err.count("\n") == 1, err
    assert needle in err, err
    assert len(err) < 700 and elapsed < 5.0, (len(err), elapsed)
    assert not out.exists()


def test_a_directory_or_a_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert f"scenario {tmp_path}: cannot read: not a regular file" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "no.yaml"), "--out", str(tmp_path / "r")]) == 2
    assert "cannot read: No such file or directory" in capsys.readouterr().err


def test_excerpt_is_bounded_and_cheap() -> None:
    shared: list[Any] = ["x"] * 9
    for _ in range(12):  # 9^13 values if walked: an excerpt never walks them all
        shared = [shared] * 9
    assert len(excerpt(shared)) <= EXCERPT_CHARS
    assert excerpt(10**5000).startswith("<a 16610-bit integer")
    long = excerpt("z" * 10**6)
    assert long.startswith("'zzz") and long.endswith("...") and len(long) == EXCERPT_CHARS
    assert excerpt(1.5) == "1.5" and excerpt([1, "a"]) == "[1, 'a']"


def test_merge_keys_are_not_duplicates() -> None:
    doc = parse_text("base: &b {x: 1}\nroad: {<<: *b, x: 2}\n", "s.yaml")
    assert doc["road"] == {"x": 2}


# ---- the sanity budget ------------------------------------------------------------------------
#: the studies' corridors and the paper-scale run's: thousands of vehicles, embedded runs only
EMBEDDED_ONLY = ("corridor_study", "paper_scale")


def test_the_shipped_scenarios_are_within_the_budget() -> None:
    for path in sorted((ROOT / "scenarios").glob("*.yaml")):
        config = load(path)
        check(config, "embedded")
        if not path.stem.startswith(EMBEDDED_ONLY):
            check(config, "lockstep", cavs_per_process=10)
    default = estimate(load(ROOT / "scenarios" / "default.yaml"), "lockstep")
    assert 20 < default.on_road < 60 and 10 < default.cav_processes < 40
    assert 30 < default.wall_s < 600  # measured: 46 s


def test_the_budget_refuses_a_full_disk_and_too_many_processes() -> None:
    config = load(ROOT / "scenarios" / "single_lane.yaml")
    with pytest.raises(RunTooLargeError, match="free for --out"):
        check(config, "embedded", free_bytes=1e6)
    study = load(ROOT / "scenarios" / "corridor_study.yaml")
    with pytest.raises(RunTooLargeError, match="--cavs-per-process") as err:
        check(study, "lockstep")
    assert isinstance(err.value, UsageError) and "\n" not in str(err.value)


def test_force_skips_the_budget(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import tools.run

    class StartedError(Exception):
        pass

    def execute(request: object) -> Any:
        raise StartedError

    monkeypatch.setattr(tools.run, "execute", execute)
    path = tmp_path / "week.yaml"
    path.write_text(DEFAULT.replace("duration_s: 200", "duration_s: 604800"))
    args = ["run", str(path), "--mode", "embedded", "--out", str(tmp_path)]
    assert main(args) == 2
    assert "--force to run it anyway" in capsys.readouterr().err
    with pytest.raises(StartedError):
        main([*args, "--force"])


# ---- fuzz -----------------------------------------------------------------------------------
def _one_line_usage_error(run: Any, *args: Any) -> Any:
    """Run the loader: a result, or a one-line, bounded UsageError."""
    try:
        return run(*args)
    except ScenarioError as exc:
        assert isinstance(exc, UsageError)
        text = str(exc)
        assert "\n" not in text and len(text) < 400, text
        return None


VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(10**30), max_value=10**30)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)
FILES = [yaml.safe_load(p.read_text()) for p in sorted((ROOT / "scenarios").glob("*.yaml"))]


def _paths(node: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [path]
    if isinstance(node, dict):
        for key, value in node.items():
            out += _paths(value, (*path, key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            out += _paths(value, (*path, i))
    return out


@st.composite
def mutated(draw: st.DrawFn) -> Any:
    """A shipped scenario with a few fields replaced by anything (or new keys added)."""
    import copy

    doc = copy.deepcopy(draw(st.sampled_from(FILES)))
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        path = draw(st.sampled_from(paths[1:] if len(paths) > 1 else paths))
        node = doc
        for key in path[:-1]:
            node = node[key]
        if isinstance(node, dict) and draw(st.booleans()):
            node[draw(st.text(max_size=10))] = draw(VALUES)
        else:
            node[path[-1]] = draw(VALUES)
    return doc


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_fuzz_documents_parse_or_fail_on_one_line(doc: Any) -> None:
    _one_line_usage_error(parse, doc)
    text = yaml.safe_dump(doc, allow_unicode=True)
    loaded = _one_line_usage_error(parse_text, text.encode("utf-8"), "s.yaml")
    if loaded is not None:
        _one_line_usage_error(parse, loaded)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.binary(max_size=300)
    | st.text(alphabet=st.sampled_from("[]{}&*!:-,'\"\n #ab01.e+|>?<%@`\t\\"), max_size=300).map(
        lambda t: t.encode("utf-8")
    )
)
def test_fuzz_bytes_load_or_fail_on_one_line(data: bytes) -> None:
    started = time.perf_counter()
    doc = _one_line_usage_error(parse_text, data, "s.yaml")
    if doc is not None:
        _one_line_usage_error(parse, doc)
    assert time.perf_counter() - started < 2.0
