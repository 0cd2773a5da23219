"""Two "hosts" on one machine: Linux network namespaces joined by a veth pair.

Each host is a network namespace and a mount namespace with an empty /dev/shm of its own (so
Fast DDS's shared-memory transport cannot carry data between the two "hosts", as it could not
between two machines), held by a `sleep` process made with `unshare` (nothing is named under
/run/netns) and entered with `nsenter --net=/proc/<holder>/ns/net --mount=...`. Every process
of ours dies with the test process (PR_SET_PDEATHSIG), and the kernel frees a namespace, veth
and tmpfs and all, once its last process has gone: nothing is left behind, even when pytest is
killed.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path

_PR_SET_PDEATHSIG = 1
STOP_GRACE_S = 5.0


class NamespacesRefusedError(Exception):
    """This machine does not let us make network namespaces (the reason is the message)."""


def _die_with_parent() -> None:  # between fork and exec
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


def _run(argv: Sequence[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        list(argv), capture_output=True, text=True, timeout=30, stdin=subprocess.DEVNULL
    )


@dataclass
class Host:
    """One network namespace: a holder process, its veth end and its address."""

    name: str
    holder: subprocess.Popen[bytes]
    veth: str
    address: str

    def argv(self, command: Sequence[str], cwd: Path | None = None) -> list[str]:
        """`command` run inside this host's namespaces (network, and mount: its /dev/shm), in
        `cwd` (entering a mount namespace moves to its root otherwise)."""
        pid = self.holder.pid
        wd = [f"--wd={cwd}"] if cwd is not None else []
        return [
            "nsenter",
            f"--net=/proc/{pid}/ns/net",
            f"--mount=/proc/{pid}/ns/mnt",
            *wd,
            "--",
            *command,
        ]

    def ip(self, *args: str) -> str:
        """`ip ARGS` inside this namespace (its stdout); RuntimeError naming its error."""
        proc = _run(self.argv(["ip", *args]))
        if proc.returncode != 0:
            raise RuntimeError(f"ip {' '.join(args)} in {self.name}: {proc.stderr.strip()}")
        return proc.stdout

    def links(self) -> list[str]:
        """Names of the interfaces in this namespace (`ip -o link`)."""
        names = []
        for line in self.ip("-o", "link").splitlines():
            # "6: vb1234@if5: <BROADCAST,...> ..." -> "vb1234"
            names.append(line.split(":", 2)[1].strip().split("@")[0])
        return names

    def routes(self) -> list[str]:
        """The IPv4 and IPv6 routes of the main table, one a line."""
        return [
            line.strip()
            for family in ("-4", "-6")
            for line in self.ip(family, "route", "show").splitlines()
            if line.strip()
        ]

    def shm_device(self) -> int:
        """The device of this host's /dev/shm (Fast DDS's shared-memory segments live there)."""
        return os.stat(f"/proc/{self.holder.pid}/root/dev/shm").st_dev

    def counters(self, device: str | None = None) -> dict[str, int]:
        """The byte and packet counters of an interface (the veth end by default)."""
        info = json.loads(self.ip("-s", "-j", "link", "show", "dev", device or self.veth))[0]
        stats = info["stats64"]
        return {
            "tx_bytes": stats["tx"]["bytes"],
            "tx_packets": stats["tx"]["packets"],
            "rx_bytes": stats["rx"]["bytes"],
            "rx_packets": stats["rx"]["packets"],
        }


READY = "ready"
_HOLD = f"mount -t tmpfs -o mode=1777 platoon-shm /dev/shm && echo {READY} && exec sleep infinity"


def _holder() -> subprocess.Popen[bytes]:
    """A process in a new network namespace and mount namespace of its own (a private, empty
    /dev/shm), living as long as we do."""
    proc = subprocess.Popen(
        ["unshare", "--net", "--mount", "--propagation", "private", "--", "sh", "-c", _HOLD],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        preexec_fn=_die_with_parent,
    )
    assert proc.stdout is not None and proc.stderr is not None
    line = proc.stdout.readline().decode(errors="replace").strip()  # EOF if it failed
    if line != READY:
        proc.kill()
        proc.wait()
        error = proc.stderr.read().decode(errors="replace").strip()
        raise NamespacesRefusedError(f"unshare --net --mount: {error or 'no namespace'}")
    return proc


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.kill()
    with suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=5.0)
    for stream in (proc.stdout, proc.stderr):
        if stream is not None:
            stream.close()


@contextmanager
def two_hosts(
    addresses: tuple[str, str] = ("10.213.0.1", "10.213.0.2"), prefix_len: int = 30
) -> Iterator[tuple[Host, Host]]:
    """Two network namespaces `a` and `b`, each with `lo` up and one end of a veth pair with a
    private address, and nothing else (no other interface, no route but the veth's subnet).

    Raises `NamespacesRefusedError` (with the tool's own error) if the machine does not allow it.
    """
    for tool in ("unshare", "nsenter", "ip"):
        if shutil.which(tool) is None:
            raise NamespacesRefusedError(f"{tool} not found")
    holders: list[subprocess.Popen[bytes]] = []
    try:
        holders.append(_holder())
        holders.append(_holder())
        hosts = tuple(
            Host(name, holder, f"veth_{name}", address)
            for name, holder, address in zip(("a", "b"), holders, addresses, strict=True)
        )
        a, b = hosts
        # Both ends made directly inside their namespaces: nothing appears in ours.
        made = _run(
            [
                "ip",
                "link",
                "add",
                a.veth,
                "netns",
                str(a.holder.pid),
                "type",
                "veth",
                "peer",
                "name",
                b.veth,
                "netns",
                str(b.holder.pid),
            ]
        )
        if made.returncode != 0:
            raise NamespacesRefusedError(f"ip link add ... type veth: {made.stderr.strip()}")
        for host in hosts:
            host.ip("link", "set", "lo", "up")
            host.ip("addr", "add", f"{host.address}/{prefix_len}", "dev", host.veth)
            host.ip("link", "set", host.veth, "up")
        yield a, b
    finally:
        for holder in holders:
            _stop(holder)


@dataclass
class Process:
    """A node process inside a namespace, its output in a log file."""

    name: str
    log_path: Path
    proc: subprocess.Popen[bytes]

    def poll(self) -> int | None:
        return self.proc.poll()

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def wait_for_line(self, text: str, timeout_s: float) -> bool:
        """Until its log shows `text`; False if it exits or the time is up first."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.log():
                return True
            if self.poll() is not None:
                return text in self.log()
            time.sleep(0.05)
        return False

    def tail(self, lines: int = 15) -> str:
        return "\n".join(self.log().splitlines()[-lines:])


@dataclass
class Processes:
    """Node processes started in namespaces, stopped (SIGINT, SIGTERM, SIGKILL) at the end."""

    log_dir: Path
    cwd: Path
    started: list[Process] = field(default_factory=list)

    def start(
        self, host: Host, name: str, command: Sequence[str], env: Mapping[str, str]
    ) -> Process:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{name}.log"
        with log_path.open("wb") as log:
            proc = subprocess.Popen(
                host.argv(command, self.cwd),
                cwd=self.cwd,
                env=dict(env),
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                preexec_fn=_die_with_parent,
            )
        process = Process(name, log_path, proc)
        self.started.append(process)
        return process

    def stop(self, processes: Sequence[Process] | None = None) -> None:
        targets = list(self.started if processes is None else processes)
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [p for p in targets if p.poll() is None]
            if not alive:
                return
            for p in alive:
                p.proc.send_signal(sig)
            deadline = time.monotonic() + STOP_GRACE_S
            while time.monotonic() < deadline and any(p.poll() is None for p in alive):
                time.sleep(0.05)

    def logs(self) -> str:
        """The end of every process's log, for a failure message."""
        return "\n".join(f"--- {p.name} (exit {p.poll()}):\n{p.tail()}" for p in self.started)
