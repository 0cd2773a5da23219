"""Run isolation: each run on a ROS domain of its own, and a loud failure if another run is there.

Two runs on one domain would mix their messages (each world would take the other's beacons), so:

- :func:`claim_domain`: the launcher claims its domain with an exclusive ``flock`` on
  ``<runtime dir>/domain-<id>.lock`` (``PLATOON_RUNTIME_DIR``, default ``/tmp/platoon-domains``).
  Its node processes inherit the descriptor, so the claim lasts while any process of the run
  lives, and the kernel releases it when the last one exits, however it dies. Without a
  ``ROS_DOMAIN_ID`` of the user's (unset, or the one ``./dev`` derived, which it also exports as
  ``PLATOON_AUTO_DOMAIN_ID``) the run takes the first free domain of 1..100 from that one on;
  with one, exactly that domain, and a second run there is refused.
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
SINGLETONS = ("world", "coordinator", "platoon_recorder")
"""Nodes a run has one of each (in the root namespace)."""
GRAPH_CHECK_S = 0.5
"""How often (wall) the world looks for another run's nodes on its domain."""
LINGER_S = 3.0
"""A world that found another run stays this long in the graph, so the other run sees it too."""
REUSE_AFTER_S = 60.0
"""A domain claimed or released more recently than this is taken only if no other is free."""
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


@dataclass
class DomainClaim:
    """A claimed domain: the lock descriptor (inherited by the run's processes) and its id."""

    domain_id: int
    fd: int
    path: Path

    def release(self) -> None:
        """Close this process's descriptor (children still holding it keep the claim), noting
        the time in the lock file's mtime: a run prefers domains not used for a while."""
        if self.fd >= 0:
            with contextlib.suppress(OSError):
                os.utime(self.path)
            os.close(self.fd)
            self.fd = -1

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


def _try_lock(directory: Path, domain_id: int) -> DomainClaim | str:
    """The claim, or the holder's pid as text (may be empty) if another run has it."""
    path = directory / f"domain-{domain_id}.lock"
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
    return DomainClaim(domain_id, fd, path)


def _recently_used(path: Path) -> bool:
    try:
        return time.time() - path.stat().st_mtime < REUSE_AFTER_S
    except OSError:
        return False


def claim_domain(env: Mapping[str, str]) -> DomainClaim:
    """Claim the run's ROS domain (see the module docstring); `RunFailedError` if it cannot."""
    directory = runtime_dir(env)
    forced = forced_domain(env)
    if forced is not None:
        got = _try_lock(directory, forced)
        if isinstance(got, str):
            holder = f" (pid {got})" if got.isdigit() else ""
            raise RunFailedError(
                f"ROS_DOMAIN_ID={forced} is in use by another platoon run on this host{holder}; "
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
    # A domain just released may still list the last run's nodes (a killed participant stays in
    # the graph until its lease ends): those last.
    order.sort(key=lambda d: _recently_used(directory / f"domain-{d}.lock"))
    for domain_id in order:
        got = _try_lock(directory, domain_id)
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
