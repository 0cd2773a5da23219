"""`platoon run`: one scenario, embedded or distributed, into recordings/<run_id>/.

The run directory is built under a hidden `.<run_id>.partial` name and renamed when complete, so
an interrupted or failed run never looks like a result. It holds `scenario.yaml` (the scenario
as run, overrides applied), `summary.json`, and for distributed runs `run.mcap` with its rosbag2
`metadata.yaml`, `run.rrd`, and `logs/` of every node process.
"""

from __future__ import annotations

import json
import signal
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import yaml

from nodes.launcher import Launch
from platoon.corridor_scenario import parse_any
from platoon.metrics import format_table, moe
from platoon.multilane import CorridorConfig, CorridorResult
from platoon.sim import SimConfig
from platoon.world import planned_cav_ids


class RunError(Exception):
    """The run could not complete (a node failed); one line."""


@dataclass(frozen=True)
class RunRequest:
    """What the user asked for."""

    scenario: Path
    document: dict[str, Any]  #: the scenario as parsed YAML, overrides applied
    mode: str  #: embedded, lockstep or realtime
    out: Path
    cavs_per_process: int = 1
    timeout_s: float = 10.0
    render: bool = True
    v2v_delay_s: float = 0.0  #: real time: injected delay of the V2V beacons each CAV receives


def _run_dir(root: Path, name: str, mode: str, seed: int) -> tuple[Path, Path]:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S")
    run_id = f"{stamp}-{name}-{mode}-s{seed}"
    final, n = root / run_id, 1
    while final.exists() or (root / f".{final.name}.partial").exists():
        n += 1
        final = root / f"{run_id}-{n}"
    return final, root / f".{final.name}.partial"


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def execute(request: RunRequest) -> tuple[Path, dict[str, Any]]:
    """Run, and return the final run directory and its summary.

    SIGINT and SIGTERM stop the run cleanly (every node process stopped, nothing renamed into
    place), even when the launcher was started with SIGINT ignored (in the background).
    """
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    config = _config(request)
    final, partial = _run_dir(request.out, request.scenario.stem, request.mode, config.seed)
    partial.mkdir(parents=True)
    scenario_path = partial / "scenario.yaml"
    scenario_path.write_text(yaml.safe_dump(request.document, sort_keys=False))
    started = time.perf_counter()
    if request.mode == "embedded":
        summary = _embedded(config, partial)
    else:
        summary = _distributed(request, config, scenario_path, partial)
    if request.render and (partial / "run.mcap").exists():
        from nodes.render import render

        summary["rerun"] = render(partial).name
    summary.update(
        {
            "run_id": final.name,
            "scenario": str(request.scenario),
            "mode": request.mode,
            "launcher_wall_time_s": time.perf_counter() - started,
        }
    )
    (partial / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    partial.rename(final)
    return final, summary


def _engine_summary(config: Any, result: Any, wall: float) -> dict[str, Any]:
    """summary.json of an in-process run (single-lane or corridor engine)."""
    simulated_s = result.steps * config.model.step_s
    extra = (
        {"lane_changes": result.lane_changes, "missed_exits": result.missed_exits}
        if isinstance(result, CorridorResult)
        else {}
    )
    return {
        **extra,
        "seed": config.seed,
        "duration_s": config.duration_s,
        "step_s": config.model.step_s,
        "vehicles": int(result.trips.size),
        "on_road_at_end": result.on_road_at_end,
        "queued_at_end": result.queued_at_end,
        "collisions": result.collisions,
        "min_gap_m": result.min_gap_m,
        "takeovers": [],
        "moe": moe(result.trips),
        "wall_time_s": wall,
        "simulated_s": simulated_s,
        "real_time_factor": simulated_s / wall if wall > 0 else None,
        "vehicle_updates_per_s": result.vehicle_updates / wall if wall > 0 else None,
    }


def _config(request: RunRequest) -> SimConfig | CorridorConfig:
    """The validated configuration (single-lane, or a multi-lane corridor)."""
    return parse_any(request.document)


def _embedded(config: SimConfig | CorridorConfig, run_dir: Path) -> dict[str, Any]:
    """The engine in-process, recording /clock and /world/state as the world node would."""
    from nodes.runfile import RUN_MCAP, RunWriter
    from platoon.world import done, embedded_step, engine, snapshot
    from platoon_msgs_py import decode, qos, topics

    sim = engine(config)
    started = time.perf_counter()
    with RunWriter(run_dir / RUN_MCAP) as writer:
        clock = writer.add_channel(
            topics.CLOCK_TOPIC,
            "rosgraph_msgs/msg/Clock",
            offered_qos_yaml=qos.offered_qos_yaml(qos.CLOCK_QOS),
        )
        state = writer.add_channel(
            topics.WORLD_STATE_TOPIC,
            decode.type_name("WorldState"),
            offered_qos_yaml=qos.offered_qos_yaml(qos.WORLD_STATE_QOS),
        )
        while not done(sim):
            view = sim.begin_step()
            stamp_ns = round(sim.time_s * 1e9)
            writer.write(clock, stamp_ns, decode.encode_clock(stamp_ns))
            writer.write(state, stamp_ns, decode.encode_world_state(snapshot(sim, view), stamp_ns))
            embedded_step(sim, view)
    wall = time.perf_counter() - started
    return _engine_summary(config, sim.result(), wall)


def _distributed(
    request: RunRequest, config: SimConfig | CorridorConfig, scenario_path: Path, run_dir: Path
) -> dict[str, Any]:
    launch = Launch(run_dir / "logs")
    scenario = str(scenario_path)
    mode = ["--mode", request.mode]
    timeout = ["--timeout-s", str(request.timeout_s)]
    try:
        recorder = launch.start(
            "recorder",
            [
                "record",
                "--out",
                str(run_dir),
                "--lockstep" if request.mode == "lockstep" else "--realtime",
            ],
            essential=True,
        )
        if not launch.wait_for_line(recorder, "recorder: ready", 30.0):
            raise RunError(f"the recorder did not start: {launch.tail(recorder)}")
        # The infrastructure first: with discovery on loopback, Fast DDS pings only the first
        # few dozen participant ids of a domain, so the nodes everyone must find get the low ids.
        summary_path = run_dir / "world_summary.json"
        world = launch.start(
            "world",
            [
                "world",
                "--scenario",
                scenario,
                *mode,
                *timeout,
                "--summary",
                str(summary_path),
                "--recorded",
            ],
            essential=True,
        )
        launch.start("coordinator", ["coordinator", "--scenario", scenario], essential=True)
        if not launch.wait_for_line(world, "waiting up to", 60.0):
            raise RunError(f"the world did not start: {launch.tail(world)}")
        ids = planned_cav_ids(config)
        per = max(1, request.cavs_per_process)
        ros_args = ["--ros-args", "-p", f"v2v_delay_s:={request.v2v_delay_s}"]
        for k in range(0, len(ids), per):
            group = [str(v) for v in ids[k : k + per]]
            launch.start(
                f"cav_{'_'.join(group)}" if per == 1 else f"cavs_{k // per}",
                [
                    "cav",
                    "--scenario",
                    scenario,
                    "--id",
                    *group,
                    *mode,
                    "--exit-when-done",
                    *ros_args,
                ],
                essential=False,
            )
        sampled = 0.0
        while world.poll() is None:
            if time.monotonic() - sampled > 1.0:
                for child in launch.children:
                    child.sample_memory()
                sampled = time.monotonic()
            failed = launch.failed_essential()
            if failed is not None:
                raise RunError(
                    f"{failed.name} failed (exit {failed.poll()}): {launch.tail(failed)}"
                )
            time.sleep(0.1)
        if world.poll() != 0 or not summary_path.exists():
            raise RunError(f"the world failed (exit {world.poll()}): {launch.tail(world)}")
        others = [c for c in launch.children if c is not recorder]
        launch.stop(others)
        launch.stop([recorder])
        if recorder.poll() not in (0, None):
            raise RunError(
                f"the recorder failed (exit {recorder.poll()}): {launch.tail(recorder)}"
            )
    finally:
        launch.stop()
    summary: dict[str, Any] = json.loads(summary_path.read_text())
    summary_path.unlink()
    summary["processes"] = {
        c.name: {"exit": c.poll(), "peak_rss_mb": round(c.peak_rss_mb, 1)} for c in launch.children
    }
    return summary


def report(final: Path, summary: dict[str, Any]) -> str:
    """What the user sees at the end of a run."""
    lines = [
        f"{summary['mode']} run of {summary['scenario']} (seed {summary['seed']}): "
        f"{summary['duration_s']:g} s simulated in {summary['wall_time_s']:.1f} s wall, "
        f"{summary['vehicles']} trips, {summary['collisions']} collisions"
        + (f", {len(summary['takeovers'])} takeovers" if summary.get("takeovers") else ""),
        format_table(summary["moe"]),
        f"recording: {final}",
    ]
    return "\n".join(lines)
