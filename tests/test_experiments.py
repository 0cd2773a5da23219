"""The paper's experiments (studies.*): tables computed right, quick profile end to end,
results independent of the worker count, no collision, one-line errors."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import pytest

from platoon.engine import SimConfig
from platoon.scenario import load
from studies.cases import QUICK_SCENARIO, Case, Task
from studies.cli import main
from studies.outputs import markdown, write_outputs
from studies.report import main as report_main
from studies.runner import configuration_study
from studies.study import RunResult, Study, load_study, merge_studies, save_study
from studies.tables import fit_line, percent_change, seed_changes, table

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def fake_run(case_index: int, case: Case, seed: int, drag: bool, tt: float, delay: float,
             fuel: float) -> RunResult:  # fmt: skip
    return RunResult(
        task=Task(case_index, case, seed, drag),
        travel_time_s=tt,
        delay_s=delay,
        fuel_l=fuel,
        vehicles=100,
        cav_vehicles=50,
        mean_distance_m=13000.0,
        mean_entry_wait_s=0.0,
        arrived=100,
        on_road_at_end=0,
        queued_at_end=0,
        collisions=0,
        missed_exits=0,
        lane_changes=10,
        min_gap_m=3.0,
    )


def hand_study() -> Study:
    """Two cases, two seeds, drag off: numbers worked out by hand in the test below."""
    base, e = Case("No Platooning", "none", 0.5), Case("E", "E", 0.5)
    runs = (
        fake_run(0, base, 1, False, 1000.0, 500.0, 0.90),
        fake_run(0, base, 2, False, 1100.0, 600.0, 1.00),
        fake_run(1, e, 1, False, 945.0, 430.0, 0.81),
        fake_run(1, e, 2, False, 990.0, 480.0, 0.85),
    )
    return Study("table3", "hand", (base, e), (1, 2), (False,), runs)


def test_percent_change_matches_the_papers_table3() -> None:
    # Table 3: E's travel time 952.64 s against 1032.60 s is -7.74 %; A's fuel 0.74 vs 0.89 l
    # would be -16.85 %, the paper prints -16.48 (its means are rounded to 2 digits).
    assert percent_change(952.64, 1032.60) == pytest.approx(-7.74, abs=0.005)
    assert percent_change(1056.01, 1032.60) == pytest.approx(2.27, abs=0.005)
    assert percent_change(485.30, 561.70) == pytest.approx(-13.60, abs=0.005)


def test_table_means_over_seeds_and_changes_by_hand() -> None:
    tab = table(hand_study(), False)
    assert tab.columns == ("No Platooning", "E")
    # means over the seeds: baseline 1050 s / 550 s / 0.95 l, E 967.5 s / 455 s / 0.83 l
    assert tab.means["travel_time_s"] == pytest.approx((1050.0, 967.5))
    assert tab.means["delay_s"] == pytest.approx((550.0, 455.0))
    assert tab.means["fuel_l"] == pytest.approx((0.95, 0.83))
    assert tab.change_pct["travel_time_s"][0] is None
    assert tab.change_pct["travel_time_s"][1] == pytest.approx(100.0 * (967.5 - 1050.0) / 1050.0)
    assert tab.change_pct["delay_s"][1] == pytest.approx(-17.272727, abs=1e-5)
    assert tab.change_pct["fuel_l"][1] == pytest.approx(-12.631579, abs=1e-5)
    rows = dict(tab.rows())
    assert rows["Travel Time (s)"] == ["1050.00", "967.50"]
    assert rows["Travel Time Reduction (%)"] == ["", "-7.86"]
    # the scatter points are paired per seed: seed 1 -5.5 %, seed 2 -10 %
    x, y = seed_changes(hand_study(), False, "travel_time_s")
    assert x == [50.0, 50.0]
    assert y == pytest.approx([-5.5, -10.0])
    assert "| Travel Time Reduction (%) |  | -7.86 |" in markdown(hand_study())


def test_fit_line_slope_per_100_percent_and_r2() -> None:
    x = [10.0, 50.0, 100.0]
    fit = fit_line(x, [-0.5, -2.5, -5.0])  # -5 % per 100 % MPR, exactly
    assert fit.slope_pct_per_100 == pytest.approx(-5.0)
    assert fit.intercept_pct == pytest.approx(0.0, abs=1e-12)
    assert fit.r2 == pytest.approx(1.0)
    noisy = fit_line([0.0, 0.0, 100.0, 100.0], [1.0, -1.0, -4.0, -6.0])
    assert noisy.slope_pct_per_100 == pytest.approx(-5.0)
    assert noisy.r2 == pytest.approx(25.0 / 29.0)  # SS_tot 29, SS_res 4


def short_base() -> SimConfig:
    """The quick scenario cut further (demand 60 s, 240 s) for the worker-count check."""
    base = load(QUICK_SCENARIO)
    return replace(base, demand_until_s=60.0, duration_s=240.0)


def test_results_do_not_depend_on_the_number_of_workers(tmp_path: Path) -> None:
    base = short_base()

    def study(workers: int) -> Study:
        return configuration_study(
            "short", (1, 2), (False,), ("none", "E"), workers, progress=False, base=base
        )

    one, two = study(1), study(2)
    assert one.runs == two.runs
    assert [r.task.key for r in one.runs] == sorted(r.task.key for r in one.runs)
    for r in one.runs:
        assert r.collisions == 0
        assert r.vehicles > 0
    written = write_outputs(one, tmp_path)
    assert {p.name for p in written} >= {
        "table3_drag_off.csv", "runs.csv", "table3.md",
        "fig_configurations.png",
    }  # fmt: skip
    assert (tmp_path / "fig_configurations.png").read_bytes()[:8] == PNG_MAGIC


def test_quick_profile_runs_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "quick"
    assert main(["table4", "--quick", "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "Table 4" in printed and "Fitted slopes" in printed
    for name in ("table4_drag_off.csv", "table4_drag_on.csv", "runs.csv", "table4.md"):
        assert (out / name).stat().st_size > 0
    for name in ("fig_travel_time.png", "fig_delay.png", "fig_fuel.png"):
        assert (out / name).read_bytes()[:8] == PNG_MAGIC
    with (out / "table4_drag_off.csv").open(encoding="utf-8") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["", "0%", "50%", "100%"]
    assert [r[0] for r in rows[1:]] == [
        "Travel Time (s)", "Total Delay (s)", "Fuel (l)", "Travel Time Reduction (%)",
        "Delay Reduction (%)", "Fuel Consumption Reduction (%)",
    ]  # fmt: skip
    with (out / "runs.csv").open(encoding="utf-8") as f:
        runs = list(csv.DictReader(f))
    assert len(runs) == 3 * 2 * 2  # penetrations x seeds x drag
    assert all(int(r["collisions"]) == 0 for r in runs)
    assert all(int(r["vehicles"]) > 0 and int(r["on_road_at_end"]) == 0 for r in runs)
    # drag reduction changes the fuel booked, never the motion: same travel time and delay
    by_key: dict[tuple[str, str], list[dict[str, str]]] = {}
    for r in runs:
        by_key.setdefault((r["case"], r["seed"]), []).append(r)
    for off, on in by_key.values():
        assert (off["drag_reduction"], on["drag_reduction"]) == ("false", "true")
        assert (off["travel_time_s"], off["delay_s"]) == (on["travel_time_s"], on["delay_s"])
    assert any(off["fuel_l"] != on["fuel_l"] for off, on in by_key.values())
    md = (out / "table4.md").read_text(encoding="utf-8")
    assert "fuel.drag_reduction: false" in md and "fuel.drag_reduction: true" in md
    # study.json holds the whole study: the report needs no re-run
    assert markdown(load_study(out / "study.json")) == md


def test_both_lane_readings_in_one_command(tmp_path: Path) -> None:
    """`--cav-lanes both`: one study per reading, the dedicated one beside the other."""
    out = tmp_path / "t4"
    argv = ["table4", "--quick", "--seeds", "1", "--penetrations", "0,100", "--drag", "off"]
    assert main([*argv, "--cav-lanes", "both", "--out", str(out), "--no-progress"]) == 0
    free, dedicated = (
        load_study(out / "study.json"),
        load_study(tmp_path / "t4_dedicated" / "study.json"),
    )
    assert (free.cav_lanes, dedicated.cav_lanes) == ("free", "dedicated")
    assert free.runs[0] == dedicated.runs[0]  # 0 % MPR: no CAV, the readings cannot differ
    assert free.runs[1] != dedicated.runs[1]


@pytest.mark.parametrize(
    "argv",
    [
        ["table5"],
        ["table3", "--seeds", "0"],
        ["table3", "--penetrations", "0,50"],
        ["table4", "--penetrations", "0,150"],
        ["table3", "--scenario", "/nonexistent/corridor.yaml"],
        ["table3", "--bogus"],
        ["table3", "--cav-lanes", "shared"],
        ["table3", "--cav-lanes", "both", "--merge-with", "/tmp"],
    ],
)
def test_bad_arguments_give_one_line_and_exit_2(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("platoon: error: ")
    assert err.count("\n") == 1


def test_report_fills_the_discussion_from_the_studies(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "table3"
    folder.mkdir()
    save_study(hand_study(), folder / "study.json")
    discussion = tmp_path / "discussion.md"
    discussion.write_text("E cuts travel time by {{t3.E.travel_time_s.pct}} % over "
                          "{{t3.runs}} simulations.\n")  # fmt: skip
    out = tmp_path / "docs" / "results.md"
    args = ["--table3", str(folder), "--discussion", str(discussion), "--out", str(out)]
    assert report_main(args) == 0
    text = out.read_text(encoding="utf-8")
    # by hand: 967.5 s against 1050 s is -7.86 %; two cases x two seeds
    assert "E cuts travel time by -7.86 % over 4 simulations." in text
    assert "| Travel Time (s) | 1050.0 (1032.6) | 967.5 (952.64) |" in text
    discussion.write_text("{{t3.Z.fuel_l}}\n")
    assert report_main(args) == 2
    assert "unknown number {{t3.Z.fuel_l}}" in capsys.readouterr().err
    assert text == out.read_text(encoding="utf-8")  # the good document stays as it was
    assert report_main(["--table3", str(tmp_path / "none"), "--out", str(out)]) == 2


def test_a_study_grows_seed_by_seed() -> None:
    whole = hand_study()
    first, second = (
        replace(whole, seeds=(k,), runs=tuple(r for r in whole.runs if r.task.seed == k))
        for k in (1, 2)
    )
    assert merge_studies(second, first) == whole
    assert table(merge_studies(first, second), False) == table(whole, False)
    with pytest.raises(ValueError, match="seeds overlap"):
        merge_studies(first, first)
    with pytest.raises(ValueError, match="not the same study"):
        merge_studies(first, replace(second, kind="table4"))
    with pytest.raises(ValueError, match="not the same study"):
        merge_studies(first, replace(second, cav_lanes="dedicated"))


def test_the_report_sets_the_dedicated_lane_variant_beside_the_default(tmp_path: Path) -> None:
    """Issue 11: both lane readings in one document, each from its own study.json, and the
    discussion may quote either (`t3.` and `t3d.`)."""
    free = hand_study()
    dedicated = replace(free, cav_lanes="dedicated", runs=tuple(
        replace(r, travel_time_s=2 * r.travel_time_s) for r in free.runs))  # fmt: skip
    args = []
    for name, study in (("table3", free), ("table3_dedicated", dedicated)):
        (tmp_path / name).mkdir()
        save_study(study, tmp_path / name / "study.json")
        args += [f"--{name.replace('_', '-')}", str(tmp_path / name)]
    assert load_study(tmp_path / "table3_dedicated" / "study.json").cav_lanes == "dedicated"
    discussion = tmp_path / "discussion.md"
    discussion.write_text("{{t3.E.travel_time_s}} s free, {{t3d.E.travel_time_s}} s dedicated\n")
    out = tmp_path / "results.md"
    assert report_main([*args, "--discussion", str(discussion), "--out", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    assert "967.5 s free, 1935.0 s dedicated" in text
    assert "configurations A-E; CAVs choose lanes freely" in text
    assert "configurations A-E; CAVs keep to the platooning lanes" in text
    assert "| table3 (free) |" in text and "| table3 (dedicated) |" in text
