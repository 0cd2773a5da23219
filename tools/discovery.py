"""Fast DDS's discovery server for a run, on loopback: a central server instead of every
participant pinging every other (ROS 2's "Using Fast DDS Discovery Server as discovery protocol").

Why a run needs it: with `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`, rmw_fastrtps pings the
ports of participant ids 0-31 only (`maxInitialPeersRange` 32). A participant beyond them finds
the first 32 (it pings them) but no other participant beyond them, so two CAV processes started
33rd and 34th never match: the CAV behind waits for the beacon of the one ahead until the world
takes it over (measured: 8 takeovers in a 50-process run). A run of more than
`SIMPLE_DISCOVERY_MAX_PROCESSES` processes therefore gets the server unless told otherwise.

`platoon run --discovery-server` starts `fast-discovery-server` (it ships in the Fast DDS wheels)
listening on 127.0.0.1 only, at a port of the run's own domain, and makes every node of the
launch its client (`ROS_DISCOVERY_SERVER`). A client learns only the endpoints it matches, which
is all a node needs to publish and subscribe; the recorder finds the per-vehicle topics in the
graph, so it is a super client (`ROS_SUPER_CLIENT`), which learns them all.
"""

from __future__ import annotations

import shutil

from platoon.errors import RunFailedError
from tools.launcher import Launch

SERVER = "fast-discovery-server"
BASE_PORT = 11811  #: Fast DDS's default; a run on domain d listens at BASE_PORT + d
READY_LINE = "Server is running"
START_TIMEOUT_S = 30.0
LOCALHOST_PEER_IDS = 32  #: participant ids rmw_fastrtps pings with LOCALHOST discovery
#: processes of a run that simple discovery serves: the 32 ids less a few for what else runs on
#: the domain (the discovery server itself, an attacker, a user's `ros2 topic echo`)
SIMPLE_DISCOVERY_MAX_PROCESSES = LOCALHOST_PEER_IDS - 4


def needs_server(processes: int, asked: bool | None) -> bool:
    """Whether a run of `processes` DDS participants uses the server: as asked, else when
    simple discovery on loopback would leave some of them unmatched."""
    return processes > SIMPLE_DISCOVERY_MAX_PROCESSES if asked is None else asked


def server_address(domain_id: int) -> str:
    """The run's server: loopback, a port of its own domain (two runs never share one)."""
    return f"127.0.0.1:{BASE_PORT + domain_id}"


def start_discovery_server(launch: Launch, domain_id: int) -> dict[str, str]:
    """Start the server as an essential child, make every later child of `launch` its client,
    and return the environment that makes a node a super client (for the recorder)."""
    program = shutil.which(SERVER, path=launch.env.get("PATH"))
    if program is None:
        raise RunFailedError(f"--discovery-server: {SERVER} is not on PATH (run with ./dev exec)")
    address = server_address(domain_id)
    host, port = address.split(":")
    server = launch.start(
        "discovery_server",
        ["-i", "0", "-l", host, "-p", port],
        essential=True,
        program=(program,),
    )
    if not launch.wait_for_line(server, READY_LINE, START_TIMEOUT_S):
        raise RunFailedError(f"the discovery server did not start: {launch.reason(server)}")
    launch.env["ROS_DISCOVERY_SERVER"] = address
    return {"ROS_SUPER_CLIENT": "TRUE"}
