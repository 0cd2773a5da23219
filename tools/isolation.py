"""Run isolation: each run on a ROS domain of its own, and a loud failure if another run is there.

Two runs on one domain would mix their messages (each world would take the other's beacons), so:

- :func:`claim_domain`: the launcher claims its domain with an exclusive ``flock`` on
  ``<runtime dir>/domain-<id>.lock`` (``PLATOON_RUNTIME_DIR``, default ``/tmp/platoon-domains``).
  Its node processes inherit the descriptor, so the claim lasts while any process of the run
  lives, and the kernel releases it when the last one exits, however it dies. Without a
  ``ROS_DOMAIN_ID`` of the user's (unset, or the one ``./dev`` derived, which it also exports as
  ``PLATOON_AUTO_DOMAIN_ID``) the run takes the first free domain of 1..100 from that one on;
  with one, exactly that domain, and a second run there is refused. A run of more than
  120 participants binds ports of the next domain too (:func:`domains_spanned`),
  so it claims those domains as well.
- :func:`foreign_nodes`: the lock sees only runs of this host that share the runtime dir, so the
  world node also checks the ROS graph. A second ``world``, ``coordinator`` or
  ``platoon_recorder``, or a CAV node of a vehicle that is not one of the run's CAVs or that is
  there twice, belongs to another run, and the run fails naming what it saw.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
import tempfile
import time
from collections import Counter
from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

from platoon.errors import RunFailedError

AUTO_DOMAINS = range(1, 101)
"""Domains a run may claim by itself (``./dev`` derives its default from the same range)."""
AUTO_MARKER = "PLATOON_AUTO_DOMAIN_ID"
"""Set by ``./dev`` to the ``ROS_DOMAIN_ID`` it derived: that one is a hint, not the user's."""
RUNTIME_DIR_VAR = "PLATOON_RUNTIME_DIR"
WORLD_NODE, COORDINATOR_NODE, RECORDER_NODE = "world", "coordinator", "platoon_recorder"
SINGLETONS = (WORLD_NODE, COORDINATOR_NODE, RECORDER_NODE)
"""Nodes a run has one of each (in the root namespace)."""
GRAPH_CHECK_S = 0.5
"""How often (wall) the world looks for another run's nodes on its domain."""
LINGER_S = 3.0
"""A world that found another run stays this long in the graph, so the other run sees it too."""
REUSE_AFTER_S = 60.0
"""A domain claimed or released more recently than this is taken only if no other is free."""
PORTS_PER_DOMAIN = 250
"""RTPS (DDS-RTPS 9.6.1.1): domain d's ports start at 7400 + 250 d; participant id i listens at
offsets 10 + 2 i and 11 + 2 i of them, so ids from 120 on use the next domain's ports (id 125
listens where that domain's id 0 does, and its runs would ping it)."""
_CAV = re.compile(r"cav_(\d+)")
_LISTED = 6  #: nodes named in a message, at most


def runtime_dir(env: Mapping[str, str]) -> Path:
    """Where the domain locks live (shared by every user of the host: sticky, world-writable)."""
    configured = env.get(RUNTIME_DIR_VAR)
    path = Path(configured) if configured else Path(tempfile.gettempdir()) / "platoon-domains"
    if not path.is_dir():
        path.mkdir(parents=True, exist_ok=True)
        if not configured:
            with contextlib.suppress(OSError):  # made by another user meanwhile
                os.chmod(path, 0o1777)
    return path


def domains_spanned(participants: int) -> int:
    """How many consecutive domains' ports a run of `participants` DDS participants binds."""
    highest_port = 11 + 2 * (max(participants, 1) - 1)  # the last participant's, from d's start
    return 1 + highest_port // PORTS_PER_DOMAIN


@dataclass
class DomainClaim:
    """A claimed domain (and the domains after it whose ports the run binds): the lock
    descriptors, which the run's processes inherit, and the domain's id."""

    domain_id: int
    fds: list[int]
    paths: list[Path]

    def release(self) -> None:
        """Close this process's descriptors (children still holding them keep the claim),
        noting the time in the lock files' mtime: a run prefers domains not used for a while."""
        for path in self.paths:
            with contextlib.suppress(OSError):
                os.utime(path)
        for fd in self.fds:
            os.close(fd)
        self.fds, self.paths = [], []

    def __enter__(self) -> DomainClaim:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.release()


def forced_domain(env: Mapping[str, str]) -> int | None:
    """The user's ``ROS_DOMAIN_ID``, or None if it is unset or the one ``./dev`` derived."""
    text = env.get("ROS_DOMAIN_ID", "").strip()
    if not text or text == env.get(AUTO_MARKER, "").strip():
        return None
    try:
        return int(text)
    except ValueError:
        raise RunFailedError(f"ROS_DOMAIN_ID={text[:20]!r} is not a domain number") from None


def _try_span(directory: Path, first: int, span: int) -> DomainClaim | str:
    """The claim of domains first..first+span-1, or the pid (as text, may be empty) of another
    run holding one of them."""
    fds: list[int] = []
    for domain_id in range(first, first + span):
        got = _try_lock(directory, domain_id)
        if isinstance(got, str):
            for fd in fds:
                os.close(fd)
            return got
        fds.append(got)
    paths = [_lock_path(directory, d) for d in range(first, first + span)]
    return DomainClaim(first, fds, paths)


def _lock_path(directory: Path, domain_id: int) -> Path:
    return directory / f"domain-{domain_id}.lock"


def _try_lock(directory: Path, domain_id: int) -> int | str:
    """The locked descriptor, or the holder's pid as text (may be empty) if another run has it."""
    path = _lock_path(directory, domain_id)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        writable = True
    except PermissionError:  # another user's lock file: locking needs only read access
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
        writable = False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            return holder
        raise
    if writable:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def _recently_used(path: Path) -> bool:
    try:
        return time.time() - path.stat().st_mtime < REUSE_AFTER_S
    except OSError:
        return False


def claim_domain(env: Mapping[str, str], participants: int = 1) -> DomainClaim:
    """Claim the ROS domain of a run of `participants` (and the domains after it that its ports
    reach: see the module docstring); `RunFailedError` if it cannot."""
    directory = runtime_dir(env)
    forced = forced_domain(env)
    span = domains_spanned(participants)
    if forced is not None:
        got = _try_span(directory, forced, span)
        if isinstance(got, str):
            holder = f" (pid {got})" if got.isdigit() else ""
            taken = f"{forced}" if span == 1 else f"{forced} (..{forced + span - 1}: its ports)"
            raise RunFailedError(
                f"ROS_DOMAIN_ID={taken} is in use by another platoon run on this host{holder}; "
                "two runs on one domain would mix their messages: unset ROS_DOMAIN_ID to let "
                "each run claim a free domain, or give this one another"
            )
        return got
    try:
        hint = int(env.get("ROS_DOMAIN_ID", "") or os.getpid() % len(AUTO_DOMAINS) + 1)
    except ValueError:
        hint = AUTO_DOMAINS.start
    start = hint - AUTO_DOMAINS.start if hint in AUTO_DOMAINS else 0
    order = [AUTO_DOMAINS[(start + k) % len(AUTO_DOMAINS)] for k in range(len(AUTO_DOMAINS))]
    order = [d for d in order if d + span - 1 in AUTO_DOMAINS]
    # A domain just released may still list the last run's nodes (a killed participant stays in
    # the graph until its lease ends): those last.
    order.sort(
        key=lambda d: any(_recently_used(_lock_path(directory, e)) for e in range(d, d + span))
    )
    for domain_id in order:
        got = _try_span(directory, domain_id, span)
        if isinstance(got, DomainClaim):
            return got
    raise RunFailedError(
        f"no free ROS domain: all of {AUTO_DOMAINS.start}..{AUTO_DOMAINS.stop - 1} are claimed "
        f"by other platoon runs on this host (locks in {directory})"
    )


def foreign_nodes(nodes: Iterable[tuple[str, str]], own_cavs: Collection[int]) -> list[str]:
    """What in the graph (``(name, namespace)`` pairs) belongs to another run; [] if nothing."""
    counts = Counter(nodes)
    seen = [f"{counts[name, '/']} {name} nodes" for name in SINGLETONS if counts[name, "/"] > 1]
    cavs: dict[int, int] = {}
    for (name, namespace), n in counts.items():
        match = _CAV.fullmatch(name)
        if match is not None and namespace == f"/vehicle_{match[1]}":
            cavs[int(match[1])] = n
    for vid, n in sorted(cavs.items()):
        if vid not in own_cavs:
            seen.append(f"/vehicle_{vid}/cav_{vid} (not a CAV of this run)")
        elif n > 1:
            seen.append(f"{n} /vehicle_{vid}/cav_{vid} nodes")
    return seen


def another_run(nodes: Iterable[tuple[str, str]], own_cavs: Collection[int]) -> str | None:
    """The one line a run fails with if the graph has another run's nodes, else None."""
    seen = foreign_nodes(nodes, own_cavs)
    if not seen:
        return None
    domain = os.environ.get("ROS_DOMAIN_ID", "") or "0"
    listed = ", ".join(seen[:_LISTED])
    if len(seen) > _LISTED:
        listed += f" and {len(seen) - _LISTED} more"
    return (
        f"another run is on ROS domain {domain}: {listed}; two runs on one domain mix "
        "their messages, so this one stops (let each run claim its own domain: leave "
        "ROS_DOMAIN_ID unset)"
    )
