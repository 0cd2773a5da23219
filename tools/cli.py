"""The `platoon` command: run a scenario, start one node by hand, replay or render a recording.

    platoon run SCENARIO [--mode lockstep|realtime|embedded] [--seed N] [--duration-s S] ...
    platoon world|coordinator|cav|record ...   one node (the world waits for hand-started CAVs)
    platoon replay RUN_DIR [--rate R]          a recording back on ROS topics with its own /clock
    platoon render RUN_DIR                     a recording to a Rerun .rrd
    platoon repair RUN_DIR                     finish the recording of a run whose recorder died
    platoon study table3|table4 [--quick]      the paper's configuration study and MPR sweep
    platoon study check [--samples E:1 ...]    a study sample embedded and distributed, compared
    platoon stability [--out docs] [--quick]   the string-stability suite, docs/string_stability.md
    platoon radio [--out docs] [--seeds N]      what the V2V channel costs, docs/v2v.md
    platoon report                             docs/results.md from the studies' outputs
    platoon keys --out DIR --vehicles 1-20     a run authority, keys and certificates (V2V)

Bad input gets one line on stderr naming what is wrong and exit code 2, never a traceback: every
subcommand's `main` is wrapped by `usage_errors`, the one place that prints `platoon: error:`.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import math
import os
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn, ParamSpec

from platoon.errors import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_TERMINATED,
    EXIT_USAGE,
    RunFailedError,
    ScenarioError,
    Terminated,
    UsageError,
)

#: Subcommands that are one node (or tool) with its own argument parser: name -> module.
NODE_COMMANDS = {
    "world": "nodes.world",
    "coordinator": "nodes.coordinator",
    "cav": "nodes.cav",
    "record": "nodes.recorder",
    "replay": "nodes.replay",
    "render": "tools.render",
    "repair": "tools.runfile",
    "study": "studies.cli",
    "stability": "studies.string_stability",
    "radio": "studies.radio",
    "report": "studies.report",
    "keys": "tools.keys",
    "attack": "nodes.attacker",
    "attack-suite": "studies.security",
}
MODES = ("lockstep", "realtime", "embedded")
VEHICLE_ID_MAX = 2**32 - 1  #: uint32 on the wire; 0 means "no vehicle"
_ROS_MODULES = {"rclpy", "rcl_interfaces", "platoon_msgs", "rosgraph_msgs", "builtin_interfaces"}
_LONGEST_LINE = 600  #: characters of an error line, at most

P = ParamSpec("P")


# ---- errors: one line, exit 2 ----------------------------------------------------------------
def one_line(exc: BaseException) -> str:
    """The error's text on one line, bounded, control characters escaped."""
    text = " ".join(str(exc).split())
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    return text if len(text) <= _LONGEST_LINE else text[: _LONGEST_LINE - 3] + "..."


def usage_errors(main: Callable[P, int]) -> Callable[P, int]:
    """Wrap a subcommand's `main`: a `UsageError` becomes `platoon: error: ...` and exit 2, a
    `RunFailedError` `platoon: run failed: ...` and exit 1."""

    @functools.wraps(main)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> int:
        try:
            return main(*args, **kwargs)
        except UsageError as exc:
            print(f"platoon: error: {one_line(exc)}", file=sys.stderr, flush=True)
            return EXIT_USAGE
        except RunFailedError as exc:
            print(f"platoon: run failed: {one_line(exc)}", file=sys.stderr, flush=True)
            return EXIT_FAILED

    return wrapper


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose usage errors are one `UsageError` line (not the usage block and exit)."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{message} (see: {self.prog} --help)")


# ---- argument types ---------------------------------------------------------------------------
def seconds(lo: float, hi: float) -> Callable[[str], float]:
    """An argparse type: a finite duration in [lo, hi] s (refuses inf, nan, 1e-9 ...)."""
    return number(lo, hi, "a duration of {lo:g} to {hi:g} s")


def number(
    lo: float, hi: float, what: str = "a number of {lo:g} to {hi:g}"
) -> Callable[[str], float]:
    """An argparse type: a finite number in [lo, hi]; `what` says it in the error."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(
                f"must be {what.format(lo=lo, hi=hi)}, got {text[:40]!r}"
            )
        return value

    return parse


def whole(lo: int, hi: int, what: str = "a whole number") -> Callable[[str], int]:
    """An argparse type: an integer in [lo, hi]."""

    def parse(text: str) -> int:
        try:
            value = int(text) if len(text) <= 30 else lo - 1
        except ValueError:
            value = lo - 1
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be {what} {lo}..{hi}, got {text[:40]!r}")
        return value

    return parse


vehicle_id = whole(1, VEHICLE_ID_MAX, "a vehicle id")


def check_out_dir(path: str | Path, flag: str = "--out") -> Path:
    """A directory to write into: an existing writable one, or a new one whose parent exists."""
    out = Path(path)
    try:
        if out.exists() and not out.is_dir():
            raise UsageError(f"{flag} {out}: not a directory")
        existing = out if out.exists() else out.parent
        if not existing.is_dir():
            raise UsageError(f"{flag} {out}: the parent directory {existing} does not exist")
        if not os.access(existing, os.W_OK | os.X_OK):
            raise UsageError(f"{flag} {out}: {existing} is not writable")
    except (OSError, ValueError) as exc:  # a name too long, a NUL in it
        raise UsageError(f"{flag} {out}: not a usable path ({exc})") from None
    return out


def check_parent_dir(path: str | Path, flag: str) -> Path:
    """A file to write at the end of a run: its directory must exist now."""
    out = Path(path)
    try:
        if out.is_dir():
            raise UsageError(f"{flag} {out}: is a directory")
        if not out.parent.is_dir():
            raise UsageError(f"{flag} {out}: the directory {out.parent} does not exist")
    except (OSError, ValueError) as exc:
        raise UsageError(f"{flag} {out}: not a usable path ({exc})") from None
    return out


# ---- platoon run ------------------------------------------------------------------------------
def run_arguments(argv: list[str]) -> argparse.Namespace:
    """`platoon run`'s arguments, checked (ranges, options that apply to the mode, --out)."""
    args = build_parser().parse_args(["run", *argv])
    not_for: dict[str, tuple[str, ...]] = {
        "--timeout-s": ("embedded",),  # no node to wait for
        "--cavs-per-process": ("embedded",),  # no CAV processes
        "--discovery-server": ("embedded",),  # no DDS
        "--startup-timeout-s": ("embedded",),
    }
    for flag, modes in not_for.items():
        if getattr(args, flag[2:].replace("-", "_")) not in (None, False) and args.mode in modes:
            allowed = [m for m in MODES if m not in modes]
            raise UsageError(f"{flag}: not for --mode {args.mode} (only {' or '.join(allowed)})")
    args.timeout_s = 10.0 if args.timeout_s is None else args.timeout_s
    args.packing_given = args.cavs_per_process is not None
    args.cavs_per_process = args.cavs_per_process or 1
    args.out = check_out_dir(args.out)
    return args


def _free_bytes(out: Path) -> float | None:
    existing = out if out.exists() else out.parent
    try:
        return float(shutil.disk_usage(existing).free)
    except OSError:
        return None


def cmd_run(args: argparse.Namespace) -> int:
    """Run a scenario and print its measures."""
    from platoon.scenario import parse, read
    from platoon.scenario.budget import MAX_CAV_PROCESSES, cavs_per_process_for, check

    try:
        document = dict(_scenario_document(args.scenario, read, parse))
        if args.seed is not None:
            document["seed"] = args.seed
        channel = {
            key: value
            for key, value in (
                ("latency_s", args.v2v_delay_s),
                ("loss", args.v2v_loss),
                ("rate_hz", args.v2v_rate_hz),
            )
            if value is not None
        }
        if channel:
            given = document.get("channel")
            document["channel"] = {**(given if isinstance(given, dict) else {}), **channel}
        notes: list[str] = []
        if args.duration_s is not None:
            document["duration_s"] = args.duration_s
            notes = _leave_out_late_incidents(document, args.duration_s)
        config = parse(document)
    except ScenarioError as exc:
        raise UsageError(scenario_message(args.scenario, exc)) from None
    if not args.packing_given and args.mode != "embedded":
        packing = cavs_per_process_for(config, args.mode)
        if packing > 1:
            args.cavs_per_process = packing
            notes.append(
                f"{packing} CAV nodes per process (--cavs-per-process), to stay within the "
                f"{MAX_CAV_PROCESSES} processes a host's DDS domain holds"
            )
    for note in notes:
        print(f"platoon: note: {note}", file=sys.stderr)
    if not args.force:
        check(
            config,
            args.mode,
            cavs_per_process=args.cavs_per_process,
            free_bytes=_free_bytes(args.out),
        )
    from tools.run import RunRequest, execute, report

    request = RunRequest(
        scenario=Path(args.scenario),
        document=document,
        mode=args.mode,
        out=args.out,
        cavs_per_process=args.cavs_per_process,
        timeout_s=args.timeout_s,
        render=not args.no_render,
        keys=args.keys,
        secure=not args.insecure,
        attack=args.attack,
        discovery_server=args.discovery_server,
        startup_timeout_s=args.startup_timeout_s,
    )
    final, summary = execute(request)
    print(report(final, summary))
    return 0 if summary["collisions"] == 0 else EXIT_FAILED


def _scenario_document(path: str, read: Callable[[str], Any], parse: Callable[[Any], Any]) -> Any:
    """The file's document, validated as it is (before any override)."""
    try:
        document = read(path)
    except ScenarioError as exc:
        raise UsageError(scenario_message(path, exc)) from None
    parse(document)
    return document


def _leave_out_late_incidents(document: dict[str, Any], duration_s: float) -> list[str]:
    """A run shortened by --duration-s leaves out the incidents that would start after its end
    (an incident must start within the run), so the scenario as run says so; notes saying it."""
    incidents = document.get("incidents")
    if not isinstance(incidents, list) or not isinstance(duration_s, float):
        return []
    kept, notes = [], []
    for i, item in enumerate(incidents):
        start_s = item.get("start_s", 0.0) if isinstance(item, dict) else 0.0
        if isinstance(start_s, int | float) and start_s >= duration_s > 0:
            notes.append(
                f"--duration-s {duration_s:g} leaves out incidents[{i}] (it starts at "
                f"{start_s:g} s)"
            )
        else:
            kept.append(item)
    document["incidents"] = kept
    return notes


def scenario_message(path: str | Path, exc: ScenarioError) -> str:
    """`scenario PATH: field: problem` (or `scenario PATH: problem` for the file itself)."""
    return f"scenario {path}: {exc.problem if exc.field == str(path) else exc}"


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of `platoon run`."""
    parser = ArgumentParser(
        prog="platoon",
        description=(__doc__ or "").splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join((__doc__ or "").splitlines()[2:7]),
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scenario and print its measures")
    run.add_argument("scenario", help="scenario YAML file (see scenarios/)")
    run.add_argument(
        "--mode",
        choices=MODES,
        default="lockstep",
        help="lockstep: nodes in processes on sim time (default); realtime: on "
        "wall-clock timers; embedded: controllers in-process, for speed",
    )
    run.add_argument("--seed", type=int, help="override the scenario's seed")
    run.add_argument("--duration-s", type=float, help="override the simulated duration, s")
    run.add_argument(
        "--out",
        default=os.environ.get("PLATOON_RECORDINGS", "recordings"),
        help="directory for run outputs (default: recordings)",
    )
    run.add_argument(
        "--cavs-per-process",
        type=whole(1, 10_000),
        help="lockstep, realtime: CAV nodes hosted by each CAV process (default 1)",
    )
    run.add_argument(
        "--timeout-s",
        type=seconds(0.1, 3600.0),
        help="lockstep, realtime: wall time a CAV may take to answer before the world takes "
        "it over (default 10)",
    )
    run.add_argument(
        "--startup-timeout-s",
        type=seconds(1.0, 86400.0),
        help="lockstep, realtime: wall time the CAV nodes have to come up before the run "
        "starts (default 120 + 1 per CAV process; tools/run.py)",
    )
    run.add_argument(
        "--v2v-delay-s",
        type=seconds(0.0, 10.0),
        help="V2V latency of every beacon, s (sets channel.latency_s)",
    )
    run.add_argument(
        "--v2v-loss",
        type=number(0.0, 1.0, "a probability of 0 to 1"),
        metavar="P",
        help="V2V Bernoulli drop probability, 0..1 (sets channel.loss)",
    )
    run.add_argument(
        "--v2v-rate-hz",
        type=number(1.0, 10.0, "a rate of 1 to 10 Hz"),
        metavar="F",
        help="V2V beacons per second, 1..10 (sets channel.rate_hz)",
    )
    run.add_argument(
        "--keys",
        type=Path,
        help="lockstep, realtime: the run's key directory (`platoon keys`; default: a fresh "
        "authority for the run, deleted after it)",
    )
    run.add_argument(
        "--insecure",
        action="store_true",
        help="lockstep, realtime: no signatures (any process on the domain can speak for a "
        "vehicle)",
    )
    run.add_argument(
        "--attack",
        metavar="ARGS",
        default="",
        help="lockstep, realtime: start `platoon attack ARGS` on the run's domain (e.g. "
        '"--class 2 --target 4 --insider")',
    )
    run.add_argument(
        "--discovery-server",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="lockstep, realtime: start Fast DDS's discovery server on 127.0.0.1 and make every "
        "node its client (default: when the run has more processes than loopback discovery "
        "serves, 28; tools/discovery.py)",
    )
    run.add_argument("--no-render", action="store_true", help="skip the Rerun .rrd")
    run.add_argument(
        "--force",
        action="store_true",
        help="run even beyond the sanity budget (an estimated hour of wall time, half the "
        "free disk, or more CAV processes than a host holds)",
    )
    run.set_defaults(func=cmd_run)
    for name in NODE_COMMANDS:
        sub.add_parser(name, help=f"see: platoon {name} --help", add_help=False)
    return parser


@usage_errors
def _dispatch(argv: list[str]) -> int:
    if argv and argv[0] in NODE_COMMANDS:
        try:
            module = importlib.import_module(NODE_COMMANDS[argv[0]])
        except ModuleNotFoundError as exc:
            if (exc.name or "").split(".")[0] not in _ROS_MODULES:
                raise
            raise UsageError(
                f"{argv[0]}: needs the ROS 2 environment ({exc}); run it with ./dev exec"
            ) from None
        return int(module.main(argv[1:]))
    if argv and argv[0] == "run":
        args = run_arguments(argv[1:])
    else:
        args = build_parser().parse_args(argv)
    return int(args.func(args))


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `platoon` console script."""
    try:
        return _dispatch(sys.argv[1:] if argv is None else list(argv))
    except KeyboardInterrupt as exc:
        stopped = "terminated" if isinstance(exc, Terminated) else "interrupted"
        print(
            f"platoon: {stopped}; every node stopped (a partial run stays hidden as "
            ".<run_id>.partial)",
            file=sys.stderr,
        )
        return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED
    except BrokenPipeError:  # `platoon run ... | head`: the reader left; no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
