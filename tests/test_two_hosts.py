"""A lockstep run split over two hosts, proven on one machine (issue 12, point 3).

Host A (a network namespace) runs the recorder, the world and the coordinator; host B (another)
runs one process per CAV. The two are joined by a veth pair with private addresses and nothing
else: each namespace has `lo` and its veth end, no other interface and no route elsewhere, so
nothing the run sends can leave them; each also has a /dev/shm of its own, so Fast DDS's
shared-memory transport cannot carry anything from one to the other (as between two machines),
and the veth is the only way. Discovery is unicast only: the project's loopback range
(`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`, no multicast) plus the other host as a static peer
(`ROS_STATIC_PEERS`). The recording must equal a single-host lockstep run's message for
message, and the veth's counters must show the run's traffic crossing it.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from netns_helpers import Host, NamespacesRefusedError, Processes, two_hosts
from runtime_helpers import ROOT, messages, platoon, ros_env, run_dir_of

from platoon.engine import planned_cav_ids
from platoon.scenario import load

pytestmark = pytest.mark.ros

# scenarios/short.yaml cut down (600 m, 14 s of arrivals, 45 s): 10 trips, 5 of them CAVs, a
# stop-and-go wave from an incident, about 450 lockstep steps.
SCENARIO = """\
name: two_hosts
seed: 3
duration_s: 45
step_s: 0.1
road: {length_m: 600}
demand: {flow_vph: 1800, cav_share: 0.5, until_s: 14}
incidents:
  - {start_s: 14, duration_s: 5, speed_kmh: 0, position_m: 400}
"""

PYTHON = [sys.executable, "-m", "tools.cli"]
RUN_TIMEOUT_S = 120.0


@pytest.fixture
def hosts() -> Iterator[tuple[Host, Host]]:
    with ExitStack() as stack:
        try:
            pair = stack.enter_context(two_hosts())
        except NamespacesRefusedError as exc:
            pytest.skip(f"cannot make network namespaces here: {exc}")
        yield pair


def host_env(base: dict[str, str], peer: Host) -> dict[str, str]:
    """A node's environment on one host: the run's domain, loopback discovery (no multicast)
    and the other host as a static peer."""
    return dict(
        base,
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_STATIC_PEERS=peer.address,
        PYTHONUNBUFFERED="1",
    )


def content(run_dir: Path) -> list[tuple[str, bytes]]:
    """The sorted multiset of (topic, canonical CDR): messages of one step may come in any
    order from different publishers."""
    return sorted((topic, raw) for topic, _, _, raw in messages(run_dir))


@dataclass
class SplitRun:
    """What a split run left: the world's summary, the CAV processes' exit codes, and what
    each host sent over its veth end from the CAVs' start to the end (bytes, packets)."""

    world: dict[str, Any]
    cav_exits: dict[str, int | None]
    sent_bytes: dict[str, int]
    sent_packets: dict[str, int]


def split_run(
    hosts: tuple[Host, Host], scenario: Path, run_dir: Path, cav_ids: list[int]
) -> SplitRun:
    """The launcher's sequence (`tools.run._distributed`) with A's nodes in A and the CAVs in
    B, one process each."""
    a, b = hosts
    base = ros_env()  # one domain for both hosts
    env_a, env_b = host_env(base, b), host_env(base, a)
    summary_path = run_dir.parent / "world_summary.json"
    procs = Processes(run_dir.parent / "logs", ROOT)
    try:
        recorder = procs.start(a, "recorder", [*PYTHON, "record", "--out", str(run_dir)], env_a)
        assert recorder.wait_for_line("recorder: ready", 30.0), procs.logs()
        world = procs.start(
            a,
            "world",
            [
                *PYTHON,
                "world",
                "--scenario",
                str(scenario),
                "--summary",
                str(summary_path),
                "--recorded",
                "--startup-timeout-s",
                "60",
            ],
            env_a,
        )
        procs.start(a, "coordinator", [*PYTHON, "coordinator", "--scenario", str(scenario)], env_a)
        assert world.wait_for_line("waiting up to", 60.0), procs.logs()
        before = {h.name: h.counters() for h in hosts}
        cavs = [
            procs.start(
                b,
                f"cav_{vid}",
                [
                    *PYTHON,
                    "cav",
                    "--scenario",
                    str(scenario),
                    "--id",
                    str(vid),
                    "--exit-when-done",
                ],
                env_b,
            )
            for vid in cav_ids
        ]
        started = time.monotonic()
        while world.poll() is None and time.monotonic() - started < RUN_TIMEOUT_S:
            failed = [p for p in procs.started if p not in cavs and p.poll() not in (None, 0)]
            assert not failed, procs.logs()
            time.sleep(0.1)
        assert world.poll() == 0, procs.logs()
        procs.stop([p for p in procs.started if p is not recorder])
        procs.stop([recorder])
        assert (run_dir / "metadata.yaml").exists(), procs.logs()
    finally:
        procs.stop()
    after = {h.name: h.counters() for h in hosts}

    def delta(key: str) -> dict[str, int]:
        return {h.name: after[h.name][key] - before[h.name][key] for h in hosts}

    return SplitRun(
        world=json.loads(summary_path.read_text()),
        cav_exits={p.name: p.poll() for p in cavs},
        sent_bytes=delta("tx_bytes"),
        sent_packets=delta("tx_packets"),
    )


def assert_sealed(host: Host) -> None:
    """Nothing but lo and the veth end, no route beyond the veth's subnet: no datagram can go
    anywhere but the other namespace."""
    assert sorted(host.links()) == ["lo", host.veth], host.links()
    routes = host.routes()
    assert not [r for r in routes if r.startswith("default")], routes
    assert all(f" dev {host.veth} " in f"{r} " or " dev lo " in f"{r} " for r in routes), routes


def test_a_run_split_over_two_hosts_records_what_one_host_records(
    hosts: tuple[Host, Host], tmp_path: Path
) -> None:
    for host in hosts:
        assert_sealed(host)
    # and a /dev/shm of its own: no shared-memory segment is common to the two (or to us)
    devices = {os.stat("/dev/shm").st_dev, *(h.shm_device() for h in hosts)}
    assert len(devices) == 3, devices

    scenario = tmp_path / "two_hosts.yaml"
    scenario.write_text(SCENARIO)
    cav_ids = planned_cav_ids(load(scenario))
    assert len(cav_ids) >= 3

    t0 = time.monotonic()
    split = split_run(hosts, scenario, tmp_path / "split" / "run", cav_ids)
    split_s = time.monotonic() - t0
    for host in hosts:
        assert_sealed(host)  # still: nothing was added during the run
    assert split.world["takeovers"] == [], split.world["takeovers"]  # all answered in time
    assert split.cav_exits == {f"cav_{v}": 0 for v in cav_ids}

    t0 = time.monotonic()
    # the launcher claims a free domain itself (a domain of ros_env()'s may be another run's)
    env = ros_env()
    for name in ("ROS_DOMAIN_ID", "PLATOON_AUTO_DOMAIN_ID"):
        env.pop(name, None)
    single = run_dir_of(
        platoon(
            ["run", str(scenario), "--out", str(tmp_path / "single"), "--no-render"], env=env
        ).stdout
    )
    single_s = time.monotonic() - t0

    got, want = content(tmp_path / "split" / "run"), content(single)
    assert len(want) > 3_000
    if got != want:
        extra, missing = Counter(got) - Counter(want), Counter(want) - Counter(got)
        pytest.fail(
            f"split run differs from the single-host run: {len(got)} against {len(want)} "
            f"messages; only in the split run, by topic: "
            f"{Counter(t for t, _ in extra.elements()).most_common(8)}; only in the single-host "
            f"run: {Counter(t for t, _ in missing.elements()).most_common(8)}"
        )

    # The traffic really crossed the veth: at least every beacon (B to A, for the world and
    # the recorder) and every sensing and command message (A to B) went over it once.
    sent = split.sent_bytes
    payload = Counter[str]()
    for topic, raw in got:
        payload[topic.rsplit("/", 1)[-1]] += len(raw)
    assert sent["b"] >= payload["beacon"] > 0, (sent, payload)
    assert sent["a"] >= payload["sensing"] + payload["command"] > 0, (sent, payload)
    print(
        f"\nsplit run {split_s:.1f} s, single-host run {single_s:.1f} s, {len(got)} messages; "
        f"veth from the CAVs' start: A->B {sent['a']} B ({split.sent_packets['a']} packets), "
        f"B->A {sent['b']} B ({split.sent_packets['b']} packets); recorded payload: "
        f"beacons {payload['beacon']} B, sensing {payload['sensing']} B, "
        f"commands {payload['command']} B"
    )
