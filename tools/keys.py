"""`platoon keys`: a run authority and a key and certificate for each vehicle, the coordinator
and the world, in a directory that the nodes (on this host or another) are given.

    platoon keys --out DIR --vehicles 1-20         vehicles 1..20 (also: 1,3,7-9)
    platoon keys --out DIR --scenario S.yaml       every CAV the scenario's demand brings
                 [--validity-s S] [--force]

The directory is written whole or not at all (a hidden sibling renamed into place); an existing
non-empty one is refused unless --force. See `platoon.security.keys` for its files.
"""

from __future__ import annotations

import argparse
import sys

from platoon.errors import ScenarioError, UsageError
from platoon.security.keys import (
    COORDINATOR,
    DEFAULT_VALIDITY_S,
    MAX_VALIDITY_S,
    VEHICLE_ID_MAX,
    WORLD,
    create_authority,
    vehicle_principal,
)
from tools.cli import ArgumentParser, check_out_dir, scenario_message, seconds, usage_errors

MAX_VEHICLES = 10_000  #: vehicles one `platoon keys` issues for, at most


def vehicle_ids(text: str) -> list[int]:
    """An argparse type: `1-20`, `3`, `1,3,7-9` -> the sorted distinct ids (1..2^32-1, at most
    `MAX_VEHICLES` of them)."""
    ids: set[int] = set()
    for part in text.split(","):
        lo_text, dash, hi_text = part.strip().partition("-")
        try:
            lo = int(lo_text) if len(lo_text) <= 10 else -1
            hi = (int(hi_text) if len(hi_text) <= 10 else -1) if dash else lo
        except ValueError:
            lo = hi = -1
        if not 1 <= lo <= hi <= VEHICLE_ID_MAX:
            raise argparse.ArgumentTypeError(
                f"must be vehicle ids 1..{VEHICLE_ID_MAX} as N, N-M or a comma list, "
                f"got {text[:40]!r}"
            )
        if hi - lo + 1 + len(ids) > MAX_VEHICLES:
            raise argparse.ArgumentTypeError(f"at most {MAX_VEHICLES} vehicles, got {text[:40]!r}")
        ids.update(range(lo, hi + 1))
    return sorted(ids)


def scenario_cav_ids(path: str) -> list[int]:
    """The ids of every CAV the scenario's demand brings (a bad scenario: one `UsageError`)."""
    from platoon.engine import planned_cav_ids
    from platoon.scenario import load

    try:
        return planned_cav_ids(load(path))
    except ScenarioError as exc:
        raise UsageError(scenario_message(path, exc)) from None


def build_parser() -> ArgumentParser:
    """The command-line interface of `platoon keys`."""
    parser = ArgumentParser(
        prog="platoon keys",
        description="Issue a run authority and a key and certificate for each vehicle, the "
        "coordinator and the world.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join((__doc__ or "").splitlines()[3:6]),
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="the key directory to write")
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--vehicles", type=vehicle_ids, metavar="IDS", help="e.g. 1-20 or 1,3,7-9")
    which.add_argument("--scenario", metavar="S.yaml", help="every CAV id the scenario plans")
    parser.add_argument(
        "--validity-s",
        type=seconds(1.0, MAX_VALIDITY_S),
        default=DEFAULT_VALIDITY_S,
        metavar="S",
        help=f"how long the certificates are valid, s (default {DEFAULT_VALIDITY_S:.0f}: 30 days)",
    )
    parser.add_argument("--force", action="store_true", help="replace a non-empty --out")
    return parser


@usage_errors
def main(argv: list[str] | None = None) -> int:
    """``keys --out DIR (--vehicles IDS | --scenario S.yaml)``: write the key directory and print
    one line naming it (exit 2, one line, on bad input; nothing is written then)."""
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    out = check_out_dir(args.out)
    if out.is_dir() and any(out.iterdir()) and not args.force:
        raise UsageError(f"--out {out}: exists and is not empty (--force replaces it)")
    ids = args.vehicles if args.scenario is None else scenario_cav_ids(args.scenario)
    principals = [*(vehicle_principal(i) for i in ids), COORDINATOR, WORLD]
    create_authority(out, principals, args.validity_s, replace=args.force)
    print(f"{out}: authority.pem and keys for {len(ids)} vehicles, {COORDINATOR}, {WORLD}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
