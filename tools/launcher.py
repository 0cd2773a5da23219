"""The launcher: one run of a scenario as separate processes, watched and stopped cleanly.

It starts the recorder, the world, the coordinator and the CAV processes (one per CAV, or several
CAV nodes per process), waits for the world to finish, then stops the rest, finishes the
recording, renders it to Rerun, and moves the run directory into place. A CAV process that dies
is a fault the world absorbs (it takes the vehicle over); the world, the coordinator or the
recorder failing stops the whole run. Children die with the launcher (PR_SET_PDEATHSIG), so no
process outlives it, and they inherit the run's domain claim (`tools.isolation`).
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

STOP_GRACE_S = 5.0
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class Child:
    """One node process."""

    name: str
    argv: list[str]
    essential: bool  #: its failure stops the run
    process: subprocess.Popen[bytes] | None = None
    log_path: Path | None = None
    peak_rss_mb: float = 0.0
    cpu_s: float | None = None  #: user + system CPU of the process and its threads, once reaped

    def start(self, env: dict[str, str], log_dir: Path, pass_fds: Sequence[int] = ()) -> None:
        self.log_path = log_dir / f"{self.name}.log"
        log = self.log_path.open("wb")
        self.process = subprocess.Popen(
            self.argv,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            preexec_fn=_die_with_parent,
            pass_fds=tuple(pass_fds),
        )
        log.close()

    def exit_text(self) -> str:
        """How it ended: `exit 1`, `killed by SIGKILL`."""
        code = self.poll()
        if code is not None and code < 0:
            return f"killed by {signal.Signals(-code).name}"
        return f"exit {code}"

    def poll(self) -> int | None:
        """Its exit code, or None while it runs; reaping it notes its CPU time (`wait4`)."""
        if self.process is None:
            return None
        if self.process.returncode is None:
            try:
                pid, status, usage = os.wait4(self.process.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere (Popen.wait)
                return self.process.poll()
            if pid == 0:
                return None
            self.process.returncode = os.waitstatus_to_exitcode(status)
            self.cpu_s = usage.ru_utime + usage.ru_stime
        return self.process.returncode

    def sample_memory(self) -> None:
        """Note the process's peak resident memory (VmHWM) while it is alive."""
        if self.process is None or self.poll() is not None:
            return
        try:
            status = Path(f"/proc/{self.process.pid}/status").read_text()
        except OSError:
            return
        for line in status.splitlines():
            if line.startswith("VmHWM:"):
                self.peak_rss_mb = max(self.peak_rss_mb, int(line.split()[1]) / 1024)


@dataclass
class Launch:
    """A set of node processes sharing one DDS domain on loopback (the caller's `env` names it:
    `tools.isolation.claim_domain`)."""

    log_dir: Path
    env: dict[str, str] = field(default_factory=lambda: dict(os.environ))
    children: list[Child] = field(default_factory=list)
    pass_fds: tuple[int, ...] = ()  #: descriptors every child inherits (the domain claim)

    def __post_init__(self) -> None:
        self.env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.env.setdefault("PYTHONUNBUFFERED", "1")
        self.log_dir.mkdir(parents=True, exist_ok=True)

    def start(
        self,
        name: str,
        args: Sequence[str],
        *,
        essential: bool,
        env: dict[str, str] | None = None,
        program: Sequence[str] = (sys.executable, "-m", "tools.cli"),
    ) -> Child:
        """Start `python -m tools.cli ARGS` (or `program ARGS`) as a child, its environment the
        launch's with `env` on top."""
        child = Child(name, [*program, *args], essential)
        child.start({**self.env, **(env or {})}, self.log_dir, self.pass_fds)
        self.children.append(child)
        return child

    def wait_for_line(self, child: Child, text: str, timeout_s: float) -> bool:
        """Wait until the child's log shows `text` (its ready line), or it exits."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if child.log_path is not None and text in child.log_path.read_text(errors="replace"):
                return True
            if child.poll() is not None:
                return False
            time.sleep(0.05)
        return False

    def failed_essential(self) -> Child | None:
        """An essential child that has exited with an error."""
        for child in self.children:
            code = child.poll()
            if child.essential and code not in (None, 0):
                return child
        return None

    def stop(self, children: Sequence[Child] | None = None) -> None:
        """SIGINT, then SIGTERM, then SIGKILL after a grace period each; reap everything."""
        targets = [c for c in (children or self.children) if c.process is not None]
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [c for c in targets if c.poll() is None]
            if not alive:
                return
            for child in alive:
                assert child.process is not None
                child.process.send_signal(sig)
            deadline = time.monotonic() + STOP_GRACE_S
            while time.monotonic() < deadline and any(c.poll() is None for c in alive):
                time.sleep(0.05)

    def tail(self, child: Child, lines: int = 5) -> str:
        """The last lines of a child's log."""
        if child.log_path is None or not child.log_path.exists():
            return ""
        return "\n".join(child.log_path.read_text(errors="replace").splitlines()[-lines:])

    def reason(self, child: Child) -> str:
        """Why a child failed: its own one-line error (`platoon: ...`) if it printed one, else
        the end of its log."""
        if child.log_path is not None and child.log_path.exists():
            for line in reversed(child.log_path.read_text(errors="replace").splitlines()):
                for prefix in ("platoon: run failed: ", "platoon: error: "):
                    if line.startswith(prefix):
                        return line.removeprefix(prefix)
        return self.tail(child)
