"""`platoon run`: one scenario, embedded or distributed, into recordings/<run_id>/.

The run directory is built under a hidden `.<run_id>.partial` name and renamed when complete, so
an interrupted or failed run never looks like a result. It holds `scenario.yaml` (the scenario
as run, overrides applied), `summary.json`, and for distributed runs `run.mcap` with its rosbag2
`metadata.yaml`, `run.rrd`, and `logs/` of every node process.

A distributed run is signed: unless given `keys` (`platoon keys`), the launcher creates a run
authority with a key for every planned CAV, the world and the coordinator in a private
temporary directory, hands it to every node, and deletes it when the run ends.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import tempfile
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import yaml

from platoon.agents.world import FLEET_WAIT_S
from platoon.comms.channel import V2V_BOOKS_PREFIX, V2vCounts
from platoon.engine import SimConfig, Simulation, planned_cav_ids
from platoon.engine.summary import run_summary
from platoon.errors import EXIT_TERMINATED, RunFailedError, Terminated
from platoon.metrics import format_table
from platoon.scenario import parse
from platoon.security import COORDINATOR, WORLD, create_authority, vehicle_principal
from tools.discovery import OTHER_PARTICIPANTS, needs_server, start_discovery_server
from tools.isolation import DomainClaim, claim_domain
from tools.launcher import Child, Launch
from tools.runfile_writer import METADATA_YAML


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
    keys: Path | None = None  #: the run's key directory; None: a fresh one (see `secure`)
    secure: bool = True  #: sign and verify every message that carries authority
    attack: str = ""  #: arguments of a `platoon attack` node to start on the run's domain
    #: Fast DDS's discovery server on loopback; None: when the run needs it (`tools.discovery`)
    discovery_server: bool | None = None
    #: wall time the CAV nodes have to come up; None: `startup_timeout_s` of the run's size
    startup_timeout_s: float | None = None


STARTUP_PER_PROCESS_S = 1.0
"""Wall time a run's CAV nodes get to come up beyond the world's default, per CAV process: each
takes about 1 s of CPU to start (Python, rclpy, numpy, cryptography, DDS discovery), so 200 of
them on 2 cores need 100 s at the least."""


def startup_timeout_s(cav_processes: int) -> float:
    """The world's bound on the wait for the fleet when the user did not give one."""
    return FLEET_WAIT_S + STARTUP_PER_PROCESS_S * cav_processes


def _run_dir(root: Path, name: str, mode: str, seed: int) -> tuple[Path, Path]:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S")
    run_id = f"{stamp}-{name}-{mode}-s{seed}"
    final, n = root / run_id, 1
    while final.exists() or (root / f".{final.name}.partial").exists():
        n += 1
        final = root / f"{run_id}-{n}"
    return final, root / f".{final.name}.partial"


def _interrupt(signum: int, frame: object) -> None:
    raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt


def execute(request: RunRequest) -> tuple[Path, dict[str, Any]]:
    """Run, and return the final run directory and its summary.

    SIGINT and SIGTERM stop the run cleanly (every node process stopped, nothing renamed into
    place), even when the launcher was started with SIGINT ignored (in the background); the
    launcher then exits 130 or 143 (`tools.cli.main`). A distributed run first claims its ROS
    domain (`tools.isolation.claim_domain`).
    """
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    config = _config(request)
    claim = None
    if request.mode != "embedded":
        claim = claim_domain(os.environ, _processes(request, config) + OTHER_PARTICIPANTS)
    try:
        final, partial = _run_dir(request.out, request.scenario.stem, request.mode, config.seed)
        partial.mkdir(parents=True)
        scenario_path = partial / "scenario.yaml"
        scenario_path.write_text(yaml.safe_dump(request.document, sort_keys=False))
        started = time.perf_counter()
        if claim is None:
            summary = _embedded(config, partial)
        else:
            summary = _distributed(request, config, scenario_path, partial, claim)
    finally:
        if claim is not None:
            claim.release()
    if request.render and (partial / "run.mcap").exists():
        from tools.render import render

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


def _engine_summary(sim: Simulation, wall: float) -> dict[str, Any]:
    """summary.json of an in-process run."""
    return {**run_summary(sim, wall), "takeovers": []}


def _cav_processes(request: RunRequest, config: SimConfig) -> int:
    return -(-len(planned_cav_ids(config)) // max(1, request.cavs_per_process))


def _processes(request: RunRequest, config: SimConfig) -> int:
    """A distributed run's node processes: recorder, world, coordinator, the CAV processes and
    an attacker if there is one."""
    return 3 + _cav_processes(request, config) + bool(request.attack)


def _config(request: RunRequest) -> SimConfig:
    """The validated configuration (single-lane, or a multi-lane corridor)."""
    return parse(request.document)


def _embedded(config: SimConfig, run_dir: Path) -> dict[str, Any]:
    """The engine in-process, recording /clock and /world/state as the world node would."""
    from platoon.agents.world import embedded_step, snapshot
    from platoon_msgs_py import decode, qos
    from platoon_msgs_py.channels import CLOCK, WORLD_STATE
    from tools.runfile import RUN_MCAP, RunWriter

    sim = Simulation(config)
    started = time.perf_counter()
    with RunWriter(run_dir / RUN_MCAP) as writer:
        clock, state = (
            writer.add_channel(c.topic, c.type_name, offered_qos_yaml=qos.offered_qos_yaml(c.qos))
            for c in (CLOCK, WORLD_STATE)
        )
        while not sim.done:
            view = sim.begin_step()
            stamp_ns = round(sim.time_s * 1e9)
            writer.write(clock, stamp_ns, decode.encode_clock(stamp_ns))
            writer.write(state, stamp_ns, WORLD_STATE.encode(snapshot(sim)))
            embedded_step(sim, view)
    wall = time.perf_counter() - started
    return _engine_summary(sim, wall)


def _recorder_failed(recorder: Child, run_dir: Path) -> RunFailedError:
    """The recorder died: what is left of the recording, and how to finish it."""
    if (run_dir / METADATA_YAML).exists():  # it finished the file before it went
        return RunFailedError(f"the recorder failed ({recorder.exit_text()})")
    return RunFailedError(
        f"the recorder failed ({recorder.exit_text()}): run.mcap keeps every step but the last "
        f"(it is flushed at every step) and has no index yet: `platoon repair {run_dir}` "
        "finishes it"
    )


def _distributed(
    request: RunRequest, config: SimConfig, scenario_path: Path, run_dir: Path, claim: DomainClaim
) -> dict[str, Any]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(claim.domain_id))
    launch = Launch(run_dir / "logs", env=env, pass_fds=tuple(claim.fds))
    scenario = str(scenario_path)
    mode = ["--mode", request.mode]
    timeout = ["--timeout-s", str(request.timeout_s)]
    startup = request.startup_timeout_s
    if startup is None:
        startup = startup_timeout_s(_cav_processes(request, config))
    made_keys: Path | None = None
    if request.secure and request.keys is None:
        made_keys = Path(tempfile.mkdtemp(prefix="platoon-keys-"))
        principals = [WORLD, COORDINATOR, *map(vehicle_principal, planned_cav_ids(config))]
        create_authority(made_keys / "keys", principals)
    keys_dir = request.keys if made_keys is None else made_keys / "keys"
    keys = ["--keys", str(keys_dir)] if request.secure else []
    try:
        ids = planned_cav_ids(config)
        per = max(1, request.cavs_per_process)
        server = needs_server(_processes(request, config), request.discovery_server)
        super_client: dict[str, str] = {}
        if server:
            super_client = start_discovery_server(launch, claim.domain_id)
        recorder = launch.start(
            "recorder",
            [
                "record",
                "--out",
                str(run_dir),
                "--lockstep" if request.mode == "lockstep" else "--realtime",
            ],
            essential=True,
            env=super_client,
        )
        if not launch.wait_for_line(recorder, "recorder: ready", 30.0):
            raise RunFailedError(f"the recorder did not start: {launch.reason(recorder)}")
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
                "--startup-timeout-s",
                str(startup),
                *keys,
            ],
            essential=True,
            env=super_client,
        )
        launch.start(
            "coordinator", ["coordinator", "--scenario", scenario, *mode, *keys], essential=True
        )
        if not launch.wait_for_line(world, "waiting up to", 60.0):
            raise RunFailedError(f"the world did not start: {launch.reason(world)}")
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
                    *keys,
                ],
                essential=False,
            )
        if request.attack:
            launch.start(
                "attacker",
                ["attack", *shlex.split(request.attack), *mode, *keys],
                essential=False,
            )
        sampled = 0.0
        while world.poll() is None:
            if time.monotonic() - sampled > 1.0:
                for child in launch.children:
                    child.sample_memory()
                sampled = time.monotonic()
            failed = launch.failed_essential()
            if failed is recorder:
                raise _recorder_failed(recorder, run_dir)
            if failed is not None:
                raise RunFailedError(
                    f"the {failed.name} failed ({failed.exit_text()}): {launch.reason(failed)}"
                )
            time.sleep(0.1)
        if world.poll() != 0 or not summary_path.exists():
            raise RunFailedError(f"the world failed ({world.exit_text()}): {launch.reason(world)}")
        others = [c for c in launch.children if c is not recorder]
        launch.stop(others)
        launch.stop([recorder])
        # 143: it had to be sent SIGTERM, and finished the file on it
        if recorder.poll() not in (0, EXIT_TERMINATED) or not (run_dir / METADATA_YAML).exists():
            raise _recorder_failed(recorder, run_dir)
    finally:
        launch.stop()
        if made_keys is not None:
            shutil.rmtree(made_keys, ignore_errors=True)
    summary: dict[str, Any] = json.loads(summary_path.read_text())
    summary_path.unlink()
    cavs = _cav_books(launch.children)
    refused: dict[str, int] = dict(summary["v2v"].get("rejected", {}))  # the world's
    if request.mode == "realtime":  # each CAV's radio and clock decided: their own books
        summary["v2v"] = cavs.summary(config.model.step_s)
    for why, count in cavs.rejected.items():
        refused[why] = refused.get(why, 0) + count
    summary["v2v"]["rejected"] = dict(sorted(refused.items()))
    summary["ros_domain_id"] = claim.domain_id
    summary["discovery"] = "server" if server else "simple"
    summary["processes"] = {
        c.name: {
            "exit": c.poll(),
            "peak_rss_mb": round(c.peak_rss_mb, 1),
            "cpu_s": None if c.cpu_s is None else round(c.cpu_s, 3),
        }
        for c in launch.children
    }
    return summary


def _cav_books(children: list[Any]) -> V2vCounts:
    """The CAV nodes' V2V books (the lines they print as their vehicles leave), added up."""
    total = V2vCounts()
    for child in children:
        path = child.log_path
        if not child.name.startswith("cav") or path is None or not path.exists():
            continue
        for line in path.read_text(errors="replace").splitlines():
            if line.startswith(V2V_BOOKS_PREFIX):
                try:
                    total.merge(V2vCounts.from_json(json.loads(line[len(V2V_BOOKS_PREFIX) :])))
                except (ValueError, KeyError, TypeError):
                    continue  # not ours to trust blindly: a malformed line adds nothing
    return total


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
