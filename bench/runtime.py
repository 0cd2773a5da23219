"""Benchmark of the distributed runtime (issue 12): lockstep speed, hundreds of processes on one
host, real time at scale, and memory. Every run is a real `platoon run` (processes over DDS on
loopback, recorder included, V2V signed); the fleet is all CAVs arriving uniformly, so it is on
the road together.

Run: ./dev exec python bench/runtime.py [--lockstep 50x1 50x10 500x10] [--many 100 200]
     [--realtime 50 --realtime-s 120] [--security 50x10] [--memory]
Each part can be skipped with an empty list or 0. It prints:
- lockstep: RTF against the issue's target, messages recorded per step by topic kind, and the
  CPU of each role per step (where a step's cost goes), peak memory per CAV process;
- many processes (one CAV each, Fast DDS's discovery server): the time until the last CAV node
  was up (or how many were not up in the world's allowance), RTF, peak memory per process and
  in total, and the beacons lost (recorded beacons against recorded sensings: one answer per
  sensing);
- real time: RTF, V2V beacon latency (DDS source to receive time at the world: median, p99,
  max) and the beacon age at use in the CAVs (median, p99);
- signatures: the RTF of one lockstep run signed and `--insecure`, interleaved;
- memory: where a one-CAV process's memory goes (`bench/node_memory.py`).
Up to 100 CAVs drive one lane (one a second); more drive a 4-lane corridor (two a second).
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path
from statistics import median

import yaml

ROOT = Path(__file__).resolve().parent.parent
#: The issue's targets, RTF by (CAV nodes, per process), recorder on
TARGETS = {(50, 1): 5.0, (50, 10): 10.0, (500, 10): 1.0}
ROLES = ("world", "coordinator", "recorder", "discovery_server")


def scenario(n: int, path: Path, duration_s: float | None = None) -> Path:
    """n CAVs: one lane, one a second (n <= 100), else a 4-lane corridor, two a second; the run
    lasts 30 s past the last arrival unless `duration_s` says otherwise."""
    until = n + 0.5 if n <= 100 else n / 2 + 0.5
    doc: dict = {
        "name": f"bench{n}",
        "seed": 1,
        "duration_s": duration_s or round(until + 30),
        "step_s": 0.1,
    }
    if n <= 100:
        doc["road"] = {"length_m": 10_000}
        doc["demand"] = {
            "flow_vph": 3600,
            "cav_share": 1.0,
            "arrivals": "uniform",
            "until_s": until,
        }
    else:
        doc["corridor"] = {"links": 20, "link_length_m": 500, "lanes": 4}
        doc["demand"] = {
            "cav_share": 1.0,
            "arrivals": "uniform",
            "until_s": until,
            "od": [{"from": "start", "to": "end", "flow_vph": 7200}],
        }
    path.write_text(yaml.safe_dump(doc))
    return path


def run(args: list[str], out: Path) -> tuple[Path, dict]:
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "run", *args, "--out", str(out), "--no-render",
         "--force"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=7200,
    )  # fmt: skip
    match = re.search(r"^recording: (.+)$", proc.stdout, re.M)
    if proc.returncode != 0 or match is None:
        tail = proc.stdout[-2000:] + proc.stderr[-2000:]
        raise SystemExit(f"run failed ({proc.returncode}): {tail}")
    run_dir = Path(match.group(1))
    return run_dir, json.loads((run_dir / "summary.json").read_text())


def recorded(run_dir: Path) -> Counter[str]:
    """Messages in the recording by topic kind (`beacon`, `sensing`, `state`, ...)."""
    from mcap.reader import make_reader

    with (run_dir / "run.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    counts: Counter[str] = Counter()
    if summary is None or summary.statistics is None:
        return counts
    for channel_id, n in summary.statistics.channel_message_counts.items():
        counts[summary.channels[channel_id].topic.rsplit("/", 1)[-1]] += n
    return counts


def cav_processes(summary: dict) -> list[dict]:
    return [p for name, p in summary["processes"].items() if name.startswith("cav")]


def check(summary: dict) -> None:
    assert summary["collisions"] == 0, summary["collisions"]


def lockstep(sizes: list[tuple[int, int]], out: Path) -> None:
    print(
        f"{'CAVs':>5} {'per proc':>8} {'procs':>5} {'discovery':>9} {'sim s':>6} {'wall s':>7} "
        f"{'RTF':>6} {'target':>6} {'takeovers':>9} {'msgs/step':>9} | CPU ms per step: "
        f"{'world':>6} {'coord':>6} {'record':>6} {'CAVs':>7} | {'MB/CAV proc':>11}"
    )
    for n, per in sizes:
        run_dir, s = run([str(scenario(n, out / f"b{n}.yaml")), "--mode", "lockstep",
                          "--cavs-per-process", str(per)], out)  # fmt: skip
        check(s)
        steps = round(s["duration_s"] / s["step_s"])
        counts = recorded(run_dir)
        cpu = {r: (s["processes"].get(r, {}).get("cpu_s") or 0.0) * 1e3 / steps for r in ROLES}
        cavs = cav_processes(s)
        cav_cpu = sum(p.get("cpu_s") or 0.0 for p in cavs) * 1e3 / steps
        target = TARGETS.get((n, per))
        print(
            f"{n:>5} {per:>8} {len(cavs):>5} {s.get('discovery', '?'):>9} {s['duration_s']:>6.0f} "
            f"{s['wall_time_s']:>7.1f} {s['real_time_factor']:>6.2f} "
            f"{'' if target is None else f'{target:g}':>6} {len(s['takeovers']):>9} "
            f"{sum(counts.values()) / steps:>9.1f} | "
            f"{'':17}{cpu['world']:>6.1f} {cpu['coordinator']:>6.1f} {cpu['recorder']:>6.1f} "
            f"{cav_cpu:>7.1f} | {median(p['peak_rss_mb'] for p in cavs):>11.0f}",
            flush=True,
        )
        kinds = ", ".join(f"{k} {v / steps:.1f}" for k, v in counts.most_common())
        print(f"      recorded per step: {kinds}", flush=True)


def many(n: int, duration_s: float | None, out: Path) -> None:
    """n one-CAV processes under the discovery server; a shorter `duration_s` plans fewer
    (only the CAVs that arrive within it get a process)."""
    run_dir, s = run([str(scenario(n, out / f"many{n}.yaml", duration_s)), "--mode", "lockstep",
                      "--cavs-per-process", "1", "--discovery-server"], out)  # fmt: skip
    check(s)
    counts = recorded(run_dir)
    rss = [p["peak_rss_mb"] for p in s["processes"].values()]
    cav_rss = [p["peak_rss_mb"] for p in cav_processes(s)]
    lost = counts["sensing"] - counts["beacon"]
    if s["fleet_up_s"] is not None:
        up = f"all up in {s['fleet_up_s']:.1f} s"
    else:  # the world waits (tools.run.startup_timeout_s), then takes over the late ones
        log = (run_dir / "logs" / "world.log").read_text(errors="replace")
        late = re.search(r"CAV nodes not up after ([0-9.]+) s: \[(.*)\]", log)
        ids = [v for v in late.group(2).split(",") if v.strip()] if late else []
        allowance = late.group(1) if late else "?"
        up = f"{len(ids)} CAV nodes not up within the world's {allowance} s (taken over)"
    print(
        f"{len(cav_processes(s))} one-CAV processes, discovery server: {up}, RTF "
        f"{s['real_time_factor']:.2f} ({s['duration_s']:g} s in {s['wall_time_s']:.1f} s); peak "
        f"RSS per CAV process median {median(cav_rss):.0f} MB, max {max(cav_rss):.0f} MB; all "
        f"{len(rss)} processes {sum(rss) / 1024:.1f} GB; beacons recorded {counts['beacon']} for "
        f"{counts['sensing']} sensings: {lost} lost; takeovers {len(s['takeovers'])}, refused "
        f"{sum(s['v2v']['rejected'].values())}",
        flush=True,
    )


def realtime(n: int, duration_s: float, out: Path) -> None:
    _, s = run([str(scenario(n, out / f"rt{n}.yaml", duration_s)), "--mode", "realtime"], out)
    lat, age = s["v2v_latency_ms"], s["v2v"].get("age_at_use_s") or {}
    print(
        f"real time, {n} CAV processes, {s['duration_s']:g} s: RTF {s['real_time_factor']:.3f}; "
        f"V2V beacon latency (DDS, CAV to world) median {lat['median']:.2f} ms, p99 "
        f"{lat['p99']:.2f} ms, max {lat['max']:.2f} ms over {lat['samples']} beacons; beacon age "
        f"at use in the CAVs median {1e3 * age.get('median', float('nan')):.0f} ms, p99 "
        f"{1e3 * age.get('p99', float('nan')):.0f} ms; collisions {s['collisions']}, takeovers "
        f"{len(s['takeovers'])}",
        flush=True,
    )


def signatures(n: int, per: int, out: Path) -> None:
    """The RTF of one lockstep run signed and `--insecure`, interleaved (a noisy machine skews
    a pair less than two series)."""
    base = [str(scenario(n, out / f"sec{n}.yaml")), "--mode", "lockstep", "--cavs-per-process",
            str(per)]  # fmt: skip
    rtf = {}
    for label, extra in (("signed", []), ("insecure", ["--insecure"])):
        _, s = run([*base, *extra], out)
        check(s)
        rtf[label] = s["real_time_factor"]
    print(
        f"signatures, {n} CAV nodes {per} per process: RTF signed {rtf['signed']:.2f}, "
        f"insecure {rtf['insecure']:.2f}, ratio {rtf['signed'] / rtf['insecure']:.3f}",
        flush=True,
    )


def size(text: str) -> tuple[int, int]:
    """`50x10`: 50 CAV nodes, 10 per process."""
    n, _, per = text.partition("x")
    try:
        return int(n), int(per or 1)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not NxPER: {text!r}") from None


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--lockstep", type=size, nargs="*", default=[(50, 1), (50, 10), (500, 10)])
    parser.add_argument(
        "--many", type=int, nargs="*", default=[200], help="one-CAV processes, one run each"
    )
    parser.add_argument(
        "--many-s", type=float, help="their run's simulated time (default: all arrive, +30 s)"
    )
    parser.add_argument("--realtime", type=int, default=50, help="CAV processes (0: skip)")
    parser.add_argument("--realtime-s", type=float, default=120.0)
    parser.add_argument("--security", type=size, nargs="*", default=[(50, 10)])
    parser.add_argument("--memory", action="store_true", help="also bench/node_memory.py")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        if args.lockstep:
            lockstep(args.lockstep, out)
        for n in args.many:
            many(n, args.many_s, out)
        if args.realtime:
            realtime(args.realtime, args.realtime_s, out)
        for n, per in args.security:
            signatures(n, per, out)
    if args.memory:
        subprocess.run([sys.executable, str(ROOT / "bench" / "node_memory.py")], check=True)


if __name__ == "__main__":
    main()
