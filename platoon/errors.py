"""The project's error types, one module for all of them.

A `UsageError` (and its subclasses) is bad input, reported as one line `platoon: error: ...` with
exit code 2 by `tools.cli.usage_errors` (which wraps every subcommand); `RunFailedError` is a run
that started and could not finish (exit code 1). `str()` of each is one line.
"""

from __future__ import annotations

EXIT_FAILED = 1  #: a run failed (a node died, a collision)
EXIT_USAGE = 2  #: bad arguments or input: nothing was started
EXIT_INTERRUPTED = 130  #: Ctrl-C (128 + SIGINT)
EXIT_TERMINATED = 143  #: SIGTERM (128 + SIGTERM)


class PlatoonError(Exception):
    """Base of the project's errors."""


class Terminated(KeyboardInterrupt):
    """SIGTERM: stop as on Ctrl-C, but exit with `EXIT_TERMINATED`."""


class UsageError(PlatoonError):
    """Bad arguments or input: one line, exit code 2, nothing started."""


class ScenarioError(UsageError):
    """A scenario value is missing, of the wrong type or out of range: "field: problem"."""

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f"{field}: {problem}")
        self.field = field
        self.problem = problem


class RunTooLargeError(UsageError):
    """A run whose estimated wall time, recording or memory is beyond the sanity budget (the
    message gives the estimate; `platoon run --force` runs it anyway)."""


class RecordingError(UsageError):
    """A run directory or recording that cannot be read (missing, not an MCAP file)."""


class SecurityError(UsageError):
    """A key directory or file that cannot be used (missing, unreadable, not issued by the run's
    authority, expired); a rejected message is counted by `platoon.security.verify`, not raised."""


class RunFailedError(PlatoonError):
    """A run that started could not complete (a node failed); exit code 1."""
