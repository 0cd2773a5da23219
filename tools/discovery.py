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
is all a node needs to publish and subscribe. The recorder finds the per-vehicle topics in the
graph, and the world checks there that the recorder and the coordinator listen before the first
step (a subscription it has no publisher for, such as the recorder's to a CAV's commands, a
plain client never learns), so both are super clients (`ROS_SUPER_CLIENT`), which learn all.

Two more limits of Fast DDS bite at that scale, so the server's clients also get a participant
profile (`PROFILE_XML`, unless the user has one) that raises them:

- `mutation_tries`: each process starts from participant id 0 and, while the port is taken,
  tries the next one, 100 times by default, so the 102nd process on a domain got no discovery
  port at all (seen in `ss -uan` in a 200-process run: discovery ports for ids 0-100 only) and
  was never matched.
- the lease (`LEASE_S`): a participant not heard from for 20 s is dropped. While 100
  processes started on 2 cores, 9 of them were up (ports bound, spinning) but unknown to the
  server, so never matched; with a longer lease all 100 came up (one run each). The price: a
  CAV process killed with SIGKILL stays in the graph that long.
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
#: participants on a run's domain beyond its node processes, at most: the discovery server
#: itself, a user's `ros2 topic echo` or `ros2 node list`
OTHER_PARTICIPANTS = 4
#: processes of a run that simple discovery serves: the 32 ids less the others
SIMPLE_DISCOVERY_MAX_PROCESSES = LOCALHOST_PEER_IDS - OTHER_PARTICIPANTS


MUTATION_TRIES = 1000  #: participant ids a process may try (Fast DDS's default is 100)
LEASE_S = 300  #: a participant unheard of this long is dropped (Fast DDS's default is 20 s)
PROFILE_XML = f"""<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="platoon_many_processes" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>{LEASE_S}</sec></leaseDuration>
          </discovery_config>
          <mutation_tries>{MUTATION_TRIES}</mutation_tries>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
"""
PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def needs_server(processes: int, asked: bool | None) -> bool:
    """Whether a run of `processes` DDS participants uses the server: as asked, else when
    simple discovery on loopback would leave some of them unmatched."""
    return processes > SIMPLE_DISCOVERY_MAX_PROCESSES if asked is None else asked


def server_address(domain_id: int) -> str:
    """The run's server: loopback, a port of its own domain (two runs never share one)."""
    return f"127.0.0.1:{BASE_PORT + domain_id}"


def start_discovery_server(launch: Launch, domain_id: int) -> dict[str, str]:
    """Start the server as an essential child, make every later child of `launch` its client,
    and return the environment that makes a node a super client (the recorder, the world)."""
    program = shutil.which(SERVER, path=launch.env.get("PATH"))
    if program is None:
        raise RunFailedError(f"--discovery-server: {SERVER} is not on PATH (run with ./dev exec)")
    address = server_address(domain_id)
    host, port = address.split(":")
    if not any(launch.env.get(v) for v in PROFILE_VARS):  # a profile of the user's stays
        profile = launch.log_dir / "fastdds_profile.xml"
        profile.write_text(PROFILE_XML)
        launch.env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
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
