"""`platoon radio`: what the V2V channel costs (issue 9 point 9), generated into a document.

    platoon radio [--out docs] [--seeds 5] [--no-check]

The default scenario with the HIL drivetrain (first-order lag 0.1 s and delay 0.1 s, as
`scenarios/hil.yaml`, Ploeg et al.), under Bernoulli loss 0-90 %, Gilbert-Elliott bursts,
latency 0-0.5 s and beacon rates 1-10 Hz: collisions, the smallest gap, travel time and fuel
(eqs 15-18; all vehicles and CAVs), V2V delivered and the beacon age at use, degradations and
the CAV time in radar-only control, averaged over seeds. The sweep runs in the embedded engine,
which a lockstep run equals bit for bit (`tests/test_runtime_v2x.py`); the check runs one case
in lockstep and the HIL scenario in real time through `platoon run` and reports them beside it.
Writes `OUT/v2v.md` and `OUT/figures/v2v_channel.png`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from platoon.comms.channel import Channel
from platoon.engine import Simulation
from platoon.engine.summary import run_summary
from platoon.scenario import load

SCENARIO = "scenarios/default.yaml"
HIL = "scenarios/hil.yaml"
LAG_S, DELAY_S = 0.1, 0.1  #: the HIL drivetrain (hil.yaml)
FIGURE = "v2v_channel.png"


@dataclass(frozen=True)
class Case:
    """One channel, by the sweep it belongs to and its label there."""

    sweep: str  #: "loss", "burst", "latency", "rate"
    label: str
    x: float  #: the swept value (loss share, latency s, rate Hz); nan for bursts
    channel: Channel = field(default_factory=Channel)


def cases() -> list[Case]:
    """The sweeps of the issue: loss 0-90 %, two burst channels, latency, rate."""
    out = [Case("loss", f"loss {p:.0%}", p, Channel(loss=p)) for p in (0.0, 0.1, 0.3, 0.5, 0.9)]
    for enter, leave in ((0.02, 0.2), (0.05, 0.1)):
        burst = Channel(burst_enter=enter, burst_exit=leave)
        share = enter / (enter + leave)
        label = f"burst: {share:.0%} bad, mean burst {1 / leave:.0f} steps"
        out.append(Case("burst", label, float("nan"), burst))
    out += [
        Case("latency", f"latency {s:g} s", s, Channel(latency_s=s)) for s in (0.1, 0.2, 0.3, 0.5)
    ]
    out += [Case("rate", f"{f:g} Hz", f, Channel(rate_hz=f)) for f in (1.0, 2.0, 5.0)]
    return out


def run_case(args: tuple[Case, int]) -> dict[str, Any]:
    """One case on one seed: its summary (embedded engine)."""
    case, seed = args
    base = load(SCENARIO)
    vehicle = replace(base.model.vehicle, actuator_lag_s=LAG_S, actuator_delay_s=DELAY_S)
    config = replace(
        base,
        seed=seed,
        model=replace(base.model, vehicle=vehicle),
        v2x=replace(base.v2x, channel=case.channel),
    )
    started = time.perf_counter()
    sim = Simulation(config)
    sim.run()
    return run_summary(sim, time.perf_counter() - started)


@dataclass
class Row:
    """A case's figures over the seeds."""

    case: Case
    collisions: int
    min_gap_m: float
    travel_time_s: float  #: mean over vehicles and seeds, all vehicles
    fuel_l: float  #: mean per vehicle, all vehicles
    cav_travel_time_s: float
    cav_fuel_l: float
    delivered: float  #: share of the beacons sent that arrived
    age_p99_s: float
    degradations: int
    radar_share: float  #: of the CAV time, in radar-only control


def aggregate(case: Case, summaries: Sequence[dict[str, Any]]) -> Row:
    """Mean measures (weighted by vehicles), totals of collisions and degradations."""

    def mean(group: str, key: str) -> float:
        pairs = [(s["moe"][group][key], s["moe"][group]["vehicles"]) for s in summaries]
        pairs = [(v, n) for v, n in pairs if n and v is not None]
        return sum(v * n for v, n in pairs) / max(sum(n for _, n in pairs), 1)

    sent = sum(s["v2v"]["sent"] for s in summaries)
    delivered = sum(s["v2v"]["delivered"] for s in summaries)
    ages = [s["v2v"]["age_at_use_s"]["p99"] for s in summaries if s["v2v"]["age_at_use_s"]]
    modes = [s.get("cav_time_in_mode_s", {}) for s in summaries]
    cav_s = sum(sum(m.values()) for m in modes)
    return Row(
        case,
        sum(s["collisions"] for s in summaries),
        min(s["min_gap_m"] for s in summaries),
        mean("all", "travel_time_s"),
        mean("all", "fuel_l"),
        mean("cav", "travel_time_s"),
        mean("cav", "fuel_l"),
        delivered / sent if sent else float("nan"),
        max(ages) if ages else float("nan"),
        sum(sum(s["degradations"].values()) for s in summaries),
        sum(m.get("radar", 0.0) for m in modes) / cav_s if cav_s else 0.0,
    )


def sweep(seeds: int, workers: int) -> list[Row]:
    """Every case on seeds 1..`seeds`, in parallel processes."""
    todo = [(case, seed) for case in cases() for seed in range(1, seeds + 1)]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        results = list(pool.map(run_case, todo))
    by_case: dict[Case, list[dict[str, Any]]] = {}
    for (case, _), summary in zip(todo, results, strict=True):
        by_case.setdefault(case, []).append(summary)
    return [aggregate(case, got) for case, got in by_case.items()]


def platoon_run(scenario: str, mode: str, loss: float, out: Path) -> dict[str, Any]:
    """`platoon run` of one scenario with a lossy channel, in a fresh process: its summary."""
    args = [sys.executable, "-m", "tools.cli", "run", scenario, "--mode", mode]
    args += ["--v2v-loss", f"{loss:g}", "--out", str(out), "--no-render"]
    proc = subprocess.run(args, capture_output=True, text=True, check=False)
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("recording: ")), None)
    if line is None:
        raise RuntimeError(f"platoon run failed: {proc.stderr.strip()[-300:]}")
    summary: dict[str, Any] = json.loads((Path(line[11:]) / "summary.json").read_text())
    return summary


def checks(seed_summary: dict[str, Any]) -> list[str]:
    """Lockstep and real-time spot checks beside the embedded figures (markdown lines)."""
    lines = [
        "| run | collisions | min gap (m) | travel time (s) | fuel (l) | V2V delivered "
        "| degradations |",
        "|---|---|---|---|---|---|---|",
    ]

    def row(name: str, s: dict[str, Any]) -> str:
        v2v = s["v2v"]
        share = v2v["delivered"] / v2v["sent"] if v2v["sent"] else float("nan")
        all_ = s["moe"]["all"]
        tt = "-" if all_["travel_time_s"] is None else f"{all_['travel_time_s']:.2f}"
        fuel = "-" if all_["fuel_l"] is None else f"{all_['fuel_l']:.4f}"
        return (
            f"| {name} | {s['collisions']} | {s['min_gap_m']:.2f} | {tt} | {fuel} "
            f"| {share:.1%} | {sum(s['degradations'].values())} |"
        )

    with tempfile.TemporaryDirectory() as tmp:
        lines.append(row("default + HIL lags, loss 50 %, embedded (seed 1)", seed_summary))
        document = yaml.safe_load(Path(SCENARIO).read_text())
        document["vehicle"] = {"actuator_lag_s": LAG_S, "actuator_delay_s": DELAY_S}
        lagged = Path(tmp) / "default_hil_lags.yaml"
        lagged.write_text(yaml.safe_dump(document, sort_keys=False))
        lockstep = platoon_run(str(lagged), "lockstep", 0.5, Path(tmp))
        lines.append(row("the same, lockstep (one process per CAV)", lockstep))
        hil_embedded = platoon_run(HIL, "embedded", 0.5, Path(tmp))
        hil_realtime = platoon_run(HIL, "realtime", 0.5, Path(tmp))
        lines.append(row("hil.yaml, loss 50 %, embedded", hil_embedded))
        lines.append(row("hil.yaml, loss 50 %, real time (CAV processes)", hil_realtime))
        same = all(lockstep[k] == seed_summary[k] for k in ("moe", "v2v", "degradations"))
        degr = hil_realtime["degradations"]
        lines += [
            "",
            "Lockstep against embedded: measures, V2V books and degradations "
            + ("identical." if same else "**DIFFER**.")
            + " `hil.yaml` is 45 s of a 3 km road: nobody leaves it, so it has no trips.",
            "",
            f"Real time: degradations {json.dumps(degr)}, real-time factor "
            f"{hil_realtime['real_time_factor']:.3f}; the beacon age at use (the CAVs' own "
            f"radios) {json.dumps(hil_realtime['v2v']['age_at_use_s'])}.",
        ]
    return lines


def main(argv: Sequence[str] | None = None, prog: str = "platoon radio") -> int:
    """Run the sweep (and the checks), write the document, print where it is."""
    from studies.radio_doc import write_document
    from tools.cli import ArgumentParser, check_out_dir, whole

    parser = ArgumentParser(prog=prog, description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs"), help="where v2v.md goes")
    parser.add_argument("--seeds", type=whole(1, 100), default=5, help="seeds per case")
    parser.add_argument("--workers", type=whole(1, 64), default=os.cpu_count() or 1)
    parser.add_argument("--no-check", action="store_true", help="skip the platoon run checks")
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    out = check_out_dir(args.out)
    started = time.perf_counter()
    rows = sweep(args.seeds, args.workers)
    spot = [] if args.no_check else checks(run_case((cases()[3], 1)))
    doc = write_document(rows, spot, out, args.seeds, time.perf_counter() - started)
    worst = max(rows, key=lambda r: r.collisions)
    print(
        f"platoon radio: {len(rows)} channels x {args.seeds} seeds; collisions {worst.collisions}"
    )
    print(f"document: {doc}")
    return 0 if worst.collisions == 0 else 1


def relative(values: Sequence[float], base: float) -> np.ndarray:
    """Percent change from the perfect channel."""
    return (np.asarray(values, dtype=np.float64) / base - 1.0) * 100.0


if __name__ == "__main__":
    sys.exit(main())
