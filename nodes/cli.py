"""The `platoon` command: run a scenario, start one node by hand, replay or render a recording.

    platoon run SCENARIO [--mode lockstep|realtime|embedded] [--seed N] [--duration-s S] ...
    platoon world|coordinator|cav|record ...   one node (the world waits for hand-started CAVs)
    platoon replay RUN_DIR [--rate R]          a recording back on ROS topics with its own /clock
    platoon render RUN_DIR                     a recording to a Rerun .rrd
    platoon repair RUN_DIR                     finish the recording of a run whose recorder died
    platoon study table3|table4 [--quick]      the paper's configuration study and MPR sweep
    platoon study check [--samples E:1 ...]    a study sample embedded and distributed, compared
    platoon report                             docs/results.md from the studies' outputs

Bad input gets one line on stderr naming what is wrong and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from pathlib import Path

import yaml

EXIT_USAGE = 2

#: Subcommands that are one node (or tool) with its own argument parser: name -> module.
NODE_COMMANDS = {
    "world": "nodes.world",
    "coordinator": "nodes.coordinator",
    "cav": "nodes.cav",
    "record": "nodes.recorder",
    "replay": "nodes.replay",
    "render": "nodes.render",
    "repair": "nodes.runfile",
    "study": "nodes.study",
    "report": "platoon.report",
}


class UsageError(Exception):
    """Bad arguments or input: reported on one line, exit code 2."""


def cmd_run(args: argparse.Namespace) -> int:
    """Run a scenario and print its measures."""
    from nodes.run import RunError, RunRequest, execute, report
    from platoon.corridor_scenario import load_corridor, parse_corridor
    from platoon.scenario import ScenarioError, load, parse

    try:
        document = yaml.safe_load(Path(args.scenario).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError):
        document = None
    corridor = isinstance(document, dict) and "corridor" in document
    try:
        (load_corridor if corridor else load)(args.scenario)  # the file itself, then overrides
        assert isinstance(document, dict)
        if args.seed is not None:
            document["seed"] = args.seed
        if args.duration_s is not None:
            document["duration_s"] = args.duration_s
        (parse_corridor if corridor else parse)(document)
    except ScenarioError as exc:
        raise UsageError(f"scenario {args.scenario}: {exc}") from None
    if args.cavs_per_process < 1:
        raise UsageError("--cavs-per-process: must be >= 1")
    if not args.timeout_s > 0:
        raise UsageError("--timeout-s: must be > 0")
    if not 0 <= args.v2v_delay_s < 10:
        raise UsageError("--v2v-delay-s: must be >= 0 and < 10")
    request = RunRequest(
        scenario=Path(args.scenario),
        document=document,
        mode=args.mode,
        out=Path(args.out),
        cavs_per_process=args.cavs_per_process,
        timeout_s=args.timeout_s,
        render=not args.no_render,
        v2v_delay_s=args.v2v_delay_s,
    )
    try:
        final, summary = execute(request)
    except RunError as exc:
        print(f"platoon: run failed: {exc}", file=sys.stderr)
        return 1
    print(report(final, summary))
    return 0 if summary["collisions"] == 0 else 1


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of `platoon run`."""
    parser = argparse.ArgumentParser(
        prog="platoon",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[2:7]),
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scenario and print its measures")
    run.add_argument("scenario", help="scenario YAML file (see scenarios/)")
    run.add_argument(
        "--mode",
        choices=("lockstep", "realtime", "embedded"),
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
        type=int,
        default=1,
        help="CAV nodes hosted by each CAV process (default 1)",
    )
    run.add_argument(
        "--timeout-s",
        type=float,
        default=10.0,
        help="wall time a CAV may take to answer before the world takes it over",
    )
    run.add_argument(
        "--v2v-delay-s",
        type=float,
        default=0.0,
        help="realtime: injected delay of the V2V beacons every CAV receives, s",
    )
    run.add_argument("--no-render", action="store_true", help="skip the Rerun .rrd")
    run.set_defaults(func=cmd_run)
    for name in NODE_COMMANDS:
        sub.add_parser(name, help=f"see: platoon {name} --help", add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `platoon` console script."""
    argv = sys.argv[1:] if argv is None else argv
    try:
        if argv and argv[0] in NODE_COMMANDS:
            module = importlib.import_module(NODE_COMMANDS[argv[0]])
            return int(module.main(argv[1:]))
        args = build_parser().parse_args(argv)
        return int(args.func(args))
    except UsageError as exc:
        print(f"platoon: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(
            "platoon: interrupted; every node stopped (a partial run stays hidden as "
            ".<run_id>.partial)",
            file=sys.stderr,
        )
        return 130


if __name__ == "__main__":
    sys.exit(main())
