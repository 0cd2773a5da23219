"""Benchmark of the distributed runtime: real-time factor of lockstep runs with 10, 50 and 100
CAV nodes (one process each, and several per process), peak memory per CAV process, and the V2V
beacon latency (CAV -> world, DDS source to receive timestamps) in real-time mode.

Run: ./dev exec python bench/runtime.py [--sizes 10 50 100] [--per-process 10]
     [--security-size 50] [--security-repeats 2]
It also prints the cost of signed V2V: the RTF of the `--security-size` lockstep run signed (the
default) and `--insecure`, interleaved, with the ratio of each pair.
Every run is a real `platoon run` (processes over DDS on loopback, recorder included); the
scenario is all CAVs arriving one a second, so the fleet is on the road together.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path
from statistics import median

import yaml

ROOT = Path(__file__).resolve().parent.parent


def scenario(n: int, path: Path) -> Path:
    """All CAVs, one a second, on a road long enough to hold them all; 30 s after the last."""
    doc = {
        "name": f"bench{n}",
        "seed": 1,
        "duration_s": n + 30,
        "step_s": 0.1,
        "road": {"length_m": 10_000},
        "demand": {"flow_vph": 3600, "cav_share": 1.0, "arrivals": "uniform", "until_s": n + 0.5},
    }
    path.write_text(yaml.safe_dump(doc))
    return path


def run(args: list[str], out: Path) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "run", *args, "--out", str(out), "--no-render"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=3600,
    )
    match = re.search(r"^recording: (.+)$", proc.stdout, re.M)
    if proc.returncode != 0 or match is None:
        tail = proc.stdout[-2000:] + proc.stderr[-2000:]
        raise SystemExit(f"run failed ({proc.returncode}): {tail}")
    return json.loads((Path(match.group(1)) / "summary.json").read_text())


def cav_memory(summary: dict) -> float:
    processes = summary["processes"].items()
    peaks = [p["peak_rss_mb"] for name, p in processes if name.startswith("cav")]
    return median(peaks) if peaks else float("nan")


def signatures(n: int, per: int, repeats: int, out: Path) -> None:
    """The RTF of one lockstep run signed and `--insecure`, interleaved (a noisy machine
    skews a pair less than two series)."""
    path = scenario(n, out / f"sec{n}.yaml")
    base = [str(path), "--mode", "lockstep", "--cavs-per-process", str(per)]
    for k in range(repeats):
        rtf = {}
        for label, extra in (("signed", []), ("insecure", ["--insecure"])):
            s = run([*base, *extra], out)
            assert s["collisions"] == 0 and not s["takeovers"] and not s["v2v"]["rejected"], s
            rtf[label] = s["real_time_factor"]
        print(
            f"signatures, {n} CAV nodes {per} per process, pair {k + 1}: RTF signed "
            f"{rtf['signed']:.2f}, insecure {rtf['insecure']:.2f}, "
            f"ratio {rtf['signed'] / rtf['insecure']:.3f}",
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="*", default=[10, 50, 100])
    parser.add_argument("--per-process", type=int, default=10)
    parser.add_argument("--realtime-size", type=int, default=10)
    parser.add_argument("--security-size", type=int, default=50,
                        help="CAVs of the signed-vs-insecure comparison (0: skip it)")
    parser.add_argument("--security-repeats", type=int, default=2)
    parser.add_argument("--grouped-only", action="store_true",
                        help="skip the one-process-per-CAV runs")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        print(
            f"{'CAV nodes':>9} {'per process':>11} {'processes':>9} {'sim s':>6} {'wall s':>7} "
            f"{'RTF':>6} {'MB/CAV process':>15}"
        )
        for n in args.sizes:
            path = scenario(n, out / f"bench{n}.yaml")
            for per in (args.per_process,) if args.grouped_only else (1, args.per_process):
                s = run([str(path), "--mode", "lockstep", "--cavs-per-process", str(per)], out)
                assert s["collisions"] == 0 and not s["takeovers"], s
                procs = -(-n // per)
                print(
                    f"{n:>9} {per:>11} {procs:>9} {s['duration_s']:>6.0f} "
                    f"{s['wall_time_s']:>7.1f} {s['real_time_factor']:>6.2f} "
                    f"{cav_memory(s):>15.0f}",
                    flush=True,
                )
        if args.security_size:
            signatures(args.security_size, args.per_process, args.security_repeats, out)
        if not args.realtime_size:
            return
        n = args.realtime_size
        path = scenario(n, out / f"rt{n}.yaml")
        s = run([str(path), "--mode", "realtime"], out)
        lat = s["v2v_latency_ms"]
        print(
            f"real time, {n} CAV processes: V2V beacon latency median {lat['median']:.2f} ms, "
            f"p99 {lat['p99']:.2f} ms, max {lat['max']:.2f} ms over {lat['samples']} beacons; "
            f"collisions {s['collisions']}, RTF {s['real_time_factor']:.3f}"
        )


if __name__ == "__main__":
    main()
