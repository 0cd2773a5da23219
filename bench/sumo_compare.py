"""Benchmark: our embedded corridor engine and Eclipse SUMO side by side on the same corridor.

Run: ./dev exec python bench/sumo_compare.py [--scenario scenarios/corridor_small.yaml]
         [--penetrations 0 50 100] [--seed 1] [--out recordings/sumo_compare] [--cav-tau S]
Needs the optional SUMO (./dev exec pip install -r requirements-sumo.txt).

For each market penetration, both systems run the scenario with the same seed, so they see the
very same arrivals (times, origins, destinations, classes; `studies.sumo_export`): ours with
`Simulation`, SUMO with Krauss humans and CACC CAVs under simpla (plain `sumo` at 0 %).
One table: per class the mean travel time, delay (eq 18 in both: travel time - distance / v_f)
and fuel (ours VT-CPFM, SUMO HBEFA4 petrol Euro 4), then wall time and vehicle updates per second
(vehicle-steps / loop s, the stepping alone; wall adds start-up: TraCI's connect poll is ~1 s;
for SUMO also its own UPS statistic). Shared machine: one run is noisy.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from importlib.metadata import version
from pathlib import Path
from typing import Any

from platoon.engine import Simulation
from platoon.metrics import moe
from platoon.scenario import load
from studies.sumo_run import run_sumo
from studies.sumo_tools import require_sumo


def run_ours(scenario: Path, penetration: float, seed: int) -> dict[str, Any]:
    """Our embedded engine on the scenario, with its measures and speed."""
    config = replace(load(scenario), cav_share=penetration, seed=seed)
    start = time.perf_counter()
    result = Simulation(config).run()
    wall = time.perf_counter() - start
    return {
        "vehicles_planned": int(result.arrived),
        "vehicles_finished": int(result.trips.size),
        "moe": moe(result.trips),
        "wall_s": wall,
        "loop_s": wall,
        "vehicle_steps": result.vehicle_updates,
        "updates_per_s": result.vehicle_updates / wall,
        "notes": f"coll {result.collisions}, missed exits {result.missed_exits}",
    }


def _f(value: float | None, width: int, digits: int) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:>{width}.{digits}f}"


def table(rows: list[tuple[float, str, dict[str, Any]]]) -> str:
    """One fixed-width table: a line per penetration, system and class."""
    head = (
        f"{'CAV %':>5} {'system':<6} {'class':<7} {'trips':>6} {'travel (s)':>10} "
        f"{'delay (s)':>9} {'fuel (l)':>8} {'wall (s)':>8} {'loop (s)':>8} {'veh-upd/s':>10} "
        f"{'SUMO UPS':>9}  notes"
    )
    lines = [head, "-" * len(head)]
    for penetration, system, r in rows:
        for cls in ("all", "cav", "non_cav"):
            m = r["moe"][cls]
            if cls != "all" and not m["vehicles"]:
                continue
            first = cls == "all"
            lines.append(
                f"{100 * penetration:>5.0f} {system:<6} {cls:<7} {m['vehicles']:>6d} "
                f"{_f(m['travel_time_s'], 10, 1)} {_f(m['delay_s'], 9, 2)} "
                f"{_f(m['fuel_l'], 8, 4)} "
                + (
                    f"{r['wall_s']:>8.2f} {r['loop_s']:>8.2f} {r['updates_per_s']:>10,.0f} "
                    f"{_f(r.get('sumo_ups'), 9, 0)}  {r.get('notes', '')}"
                    if first
                    else ""
                )
            )
    return "\n".join(line.rstrip() for line in lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=Path("scenarios/corridor_small.yaml"))
    parser.add_argument("--penetrations", type=float, nargs="+", default=[0.0, 50.0, 100.0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("recordings/sumo_compare"))
    parser.add_argument(
        "--cav-tau",
        type=float,
        default=None,
        help="SUMO CACC tau, s (default h_des + s_j / v_f; h_des gives our spacing s_j + h v)",
    )
    args = parser.parse_args()
    require_sumo()
    rows: list[tuple[float, str, dict[str, Any]]] = []
    for pct in args.penetrations:
        p = pct / 100.0
        ours = run_ours(args.scenario, p, args.seed)
        sumo = run_sumo(
            args.scenario, args.out / f"p{pct:g}", p, args.seed, cav_tau_s=args.cav_tau
        )
        sumo["notes"] = (
            f"coll {sumo['collisions']}, teleports {sumo['teleports']}, "
            f"emerg. braking {sumo['emergency_braking']}, "
            f"timeLoss {sumo['time_loss_s']:.2f} s" + (", simpla" if sumo["simpla"] else "")
        )
        rows += [(p, "ours", ours), (p, "SUMO", sumo)]
        if ours["vehicles_planned"] != sumo["vehicles_planned"]:
            print(f"warning: {pct:g} %: demand differs ({ours['vehicles_planned']} vs "
                  f"{sumo['vehicles_planned']})")  # fmt: skip
    tau = rows[-1][2]["cav_tau_s"]
    sumo_release = version("eclipse-sumo")
    text = "\n".join(
        [
            f"Scenario `{args.scenario}`, seed {args.seed}, SUMO {sumo_release} with CACC tau "
            f"{tau:.2f} s; SUMO fuel: {rows[-1][2]['fuel_model']}; ours: VT-CPFM-1 (models.md "
            "s3). Command: `./dev exec python bench/sumo_compare.py "
            f"--scenario {args.scenario} --penetrations "
            f"{' '.join(f'{p:g}' for p in args.penetrations)} --seed {args.seed}`.",
            "",
            "```",
            table(rows),
            "```",
            "",
            "Vehicle updates per second, ours against SUMO's, in this run: "
            + ", ".join(
                f"{ours['updates_per_s'] / sumo['updates_per_s']:.2f}x at {100 * p:g} % MPR"
                for (p, _, ours), (_, _, sumo) in zip(rows[::2], rows[1::2], strict=True)
            )
            + ".",
        ]
    )
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sumo_compare.md").write_text(text + "\n", encoding="utf-8")
    print(f"written: {args.out / 'sumo_compare.md'}")


if __name__ == "__main__":
    main()
