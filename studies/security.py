"""`platoon attack-suite`: every attack class against a running platoon, generated into a
document (issue 10 point 7).

    platoon attack-suite [--classes 1,2,13 | ConstPos,...] [--modes lockstep,realtime]
                         [--kinds insider,outsider] [--results DIR] [--out docs] [--fresh]
    platoon attack-suite --doc-only        docs/security.md again from the results kept

Each case is one `platoon run scenarios/hil.yaml --mode M --attack "--class C --target T
--insider|--outsider --start-s 10"`: the launcher starts `platoon attack` on the run's domain
with the run's keys once the CAV nodes are up. The target is a CAV with CAVs ahead of and
behind it (`target_of`). One honest run per mode (no attacker) gives the false alarms and the
baseline of the costs. Each run's figures go to `RESULTS/<case>.json` as soon as it ends, so an
interrupted suite resumes where it stopped (a failed run is run again; `--fresh` runs everything
again); the document is written from whatever results there are. A lockstep run takes 20-40 s,
a real-time one about a minute: the full suite (18 classes x 2 kinds x 2 modes + 2) takes
about an hour.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from platoon.attacks import AttackClass, parse_class

SCENARIO = "scenarios/hil.yaml"
START_S = 10.0  #: sim time the attacks start: the platoon has formed by then
MODES = ("lockstep", "realtime")
KINDS = ("insider", "outsider")
RESULTS = Path("recordings/security")
RUN_TIMEOUT_S = 900.0  #: wall time one run may take (a DoS slows a lockstep run down)
ATTACK_PREFIX = "attack: "  #: the attacker's last line (nodes/attacker.py)
MAX_FAILURES = 3  #: runs failing in a row stop the suite (a failed run is run again on resume)


@dataclass(frozen=True)
class Case:
    """One run: a mode, and an attack class and kind (None and "honest": no attacker)."""

    mode: str
    attack: AttackClass | None = None
    kind: str = "honest"

    @property
    def key(self) -> str:
        """The file name of its results (without .json)."""
        if self.attack is None:
            return f"{self.mode}-honest"
        return f"{self.mode}-{self.attack.value:02d}-{self.attack.title}-{self.kind}"

    @property
    def label(self) -> str:
        """How the progress lines name it."""
        what = "honest" if self.attack is None else f"{self.attack.title} {self.kind}"
        return f"{self.mode} {what}"


def cases(
    modes: Sequence[str], classes: Sequence[AttackClass], kinds: Sequence[str]
) -> list[Case]:
    """Per mode: the honest run first, then every class as each kind."""
    out: list[Case] = []
    for mode in modes:
        out.append(Case(mode))
        out += [Case(mode, c, k) for c in classes for k in kinds]
    return out


def target_of(scenario: str = SCENARIO) -> int:
    """The vehicle to attack: the first planned CAV with a CAV before and after it in the
    entry order (on one lane, the vehicle ahead and the one behind), else the first with one
    behind: its lies reach a CAV that acts on them."""
    from platoon.engine import planned_cav_ids
    from platoon.scenario import load

    ids = planned_cav_ids(load(scenario))
    both = [v for v in ids if v - 1 in ids and v + 1 in ids]
    behind = [v for v in ids if v + 1 in ids]
    return (both or behind or ids)[0]


def attack_arguments(case: Case, target: int, start_s: float, scenario: str) -> str:
    """The `--attack` string of a case."""
    assert case.attack is not None
    return (
        f"--class {case.attack.value} --target {target} --{case.kind} --start-s {start_s:g} "
        f"--scenario {scenario} --seed 1"
    )


# ---- one run ------------------------------------------------------------------------------------
def run_case(
    case: Case, target: int, runs: Path, *, start_s: float, scenario: str, timeout_s: float
) -> dict[str, Any]:
    """`platoon run` of one case in a fresh process; its figures (`extract`), or an error."""
    args = [sys.executable, "-m", "tools.cli", "run", scenario, "--mode", case.mode]
    args += ["--no-render", "--out", str(runs)]
    if case.attack is not None:
        args += ["--attack", attack_arguments(case, target, start_s, scenario)]
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # loopback only
    started = time.perf_counter()
    proc = subprocess.Popen(
        args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        stdin=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)  # the launcher stops every node it started
        try:
            proc.communicate(timeout=60.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
        return {"error": f"did not finish in {timeout_s:g} s of wall time", "exit": None}
    wall_s = time.perf_counter() - started
    found = re.search(r"^recording: (.+)$", out, re.M)
    if found is None:
        return {"error": " ".join(err.split())[-400:] or f"exit {proc.returncode}",
                "exit": proc.returncode}  # fmt: skip
    result = extract(Path(found.group(1)))
    result.update({"exit": proc.returncode, "launcher_wall_s": round(wall_s, 1)})
    if result["crashed"]:  # a node died (not a usable result): run again on resume
        result["error"] = f"nodes failed: {', '.join(result['crashed'])} (see {found.group(1)})"
    elif case.attack is not None and result["attack"] is None:
        result["error"] = f"the attacker printed no books (see {found.group(1)}/logs)"
    return result


def attacker_books(run_dir: Path, summary: dict[str, Any]) -> dict[str, Any] | None:
    """The attacker's `attack: {json}` line (in summary.json, or its log)."""
    if isinstance(summary.get("attack"), dict) and "sent" in summary["attack"]:
        return dict(summary["attack"])
    for log in sorted((run_dir / "logs").glob("attack*.log")):
        lines = [ln for ln in log.read_text(errors="replace").splitlines()
                 if ln.startswith(ATTACK_PREFIX)]  # fmt: skip
        if lines:
            books: dict[str, Any] = json.loads(lines[-1][len(ATTACK_PREFIX) :])
            return books
    return None


def _refusals(detail: str) -> dict[str, int]:
    """`messages refused: implausible 13, unsigned 2` -> {reason: count}."""
    text = detail.split(":", 1)[-1]
    out: dict[str, int] = {}
    for part in text.split(","):
        words = part.split()
        if len(words) == 2 and words[1].isdigit():
            out[words[0]] = int(words[1])
    return out


def extract(run_dir: Path) -> dict[str, Any]:
    """A run's figures: summary.json's, the attacker's books, the world's refusal events (sim
    time), and the fleet's time, distance and fuel (VT-CPFM, eqs 15-17, of each vehicle's
    speed and acceleration) from /world/state: hil.yaml's 45 s end before anyone leaves the
    road, so summary.json has no trips, and /world/state carries no fuel rates."""
    from platoon.errors import EXIT_INTERRUPTED, EXIT_TERMINATED
    from platoon.model.fuel import engine_power_kw, fuel_rate_lps
    from platoon.scenario import load
    from platoon.types import EventKind
    from platoon_msgs_py.channels import WORLD_EVENTS, WORLD_STATE
    from tools.runfile import RunReader

    summary: dict[str, Any] = json.loads((run_dir / "summary.json").read_text())
    config = load(run_dir / "scenario.yaml")
    step_s = config.model.step_s
    models: dict[tuple[int, int], Any] = {}
    refused_at: list[tuple[float, dict[str, int]]] = []
    taken_over: list[tuple[float, int, str]] = []
    first: dict[int, float] = {}
    last: dict[int, float] = {}
    vehicle_s = fuel_l = 0.0
    reader = RunReader(run_dir)
    for channel, message in reader.messages([WORLD_EVENTS.topic, WORLD_STATE.topic]):
        if channel.topic == WORLD_EVENTS.topic:
            event = WORLD_EVENTS.decode(message.data)
            if event.kind is EventKind.REJECTED:
                refused_at.append((round(event.stamp_s, 3), _refusals(event.detail)))
            elif event.kind is EventKind.TAKEOVER:
                taken_over.append((round(event.stamp_s, 3), event.vehicle_id, event.detail))
            continue
        state = WORLD_STATE.decode(message.data)
        vehicle_s += state.vehicle_id.size * step_s
        rows = zip(state.vehicle_id.tolist(), state.vehicle_class.tolist(),
                   state.position_m.tolist(), state.speed_mps.tolist(),
                   state.accel_mps2.tolist(), strict=True)  # fmt: skip
        for vid, cls, x, v, a in rows:
            first.setdefault(vid, x)
            last[vid] = x
            model = models.get((vid, cls))
            if model is None:
                model = models[vid, cls] = config.model_of(vid, cls)
            power = engine_power_kw(v, a, model.vehicle, model.road)
            fuel_l += float(fuel_rate_lps(power, model.fuel)) * step_s
    keep = ("collisions", "takeovers", "misbehaviour", "signed", "degradations", "min_gap_m",
            "duration_s", "wall_time_s", "cav_time_in_mode_s", "moe")  # fmt: skip
    return {
        "run_dir": str(run_dir),
        **{k: summary.get(k) for k in keep},
        "rejected": dict(summary.get("v2v", {}).get("rejected", {})),
        "crashed": sorted(
            name
            for name, p in (summary.get("processes") or {}).items()
            if p.get("exit") not in (0, EXIT_INTERRUPTED, EXIT_TERMINATED, None)
        ),  # fmt: skip
        "attack": attacker_books(run_dir, summary),
        "refused_at": refused_at,
        "takeover_events": taken_over,
        "fleet": {
            "vehicles": len(first),
            "vehicle_s": round(vehicle_s, 3),
            "distance_m": round(sum(last[v] - first[v] for v in first), 3),
            "fuel_l": round(fuel_l, 6),
        },
    }


# ---- the measures -------------------------------------------------------------------------------
RECEIVERS = 2  #: receivers of a forged beacon (the world, the CAV behind) if not counted


def _per_km(fleet: dict[str, Any]) -> tuple[float, float]:
    """(s per vehicle-km, l per 100 vehicle-km) of a run."""
    km = fleet["distance_m"] / 1000.0
    if km <= 0:
        return math.nan, math.nan
    return fleet["vehicle_s"] / km, fleet["fuel_l"] / km * 100.0


def measures(result: dict[str, Any], honest: dict[str, Any] | None) -> dict[str, Any]:
    """The document's figures of one attack run against the honest run of its mode (defined
    in the document, `studies/security_doc.DEFINITIONS`)."""
    books = result.get("attack") or {}
    sent = int(books.get("total", 0))
    base = (honest or {}).get("rejected", {})
    excess = {r: n - base.get(r, 0) for r, n in result.get("rejected", {}).items()}
    excess = {r: n for r, n in sorted(excess.items()) if n > 0}
    refused = sum(excess.values())
    first = books.get("first_s")
    identities = {books.get("target"), *books.get("sybil_ids", [])}
    flagged = [
        m["t_s"] for m in result.get("misbehaviour") or []
        if m.get("suspect") in identities and first is not None and m["t_s"] >= first
    ]  # fmt: skip
    flagged_s = min(flagged) if flagged else None
    after = 0
    if flagged_s is not None:
        after = sum(n for s, n in books.get("sent_per_s", {}).items() if int(s) >= flagged_s)
    told = [
        t for t, got in result.get("refused_at", [])
        if first is not None and t >= first and any(r in excess for r in got)
    ]  # fmt: skip
    told_s = min(told) if told else None
    detected = [t for t in (told_s, flagged_s) if t is not None]
    deliveries = int(books.get("deliveries", RECEIVERS * sent))
    refused_share = min(refused / deliveries, 1.0) if deliveries else math.nan
    after_share = after / sent if sent else math.nan
    out: dict[str, Any] = {
        "sent": sent,
        "refused": refused,
        "reasons": excess,
        "refused_share": refused_share,
        "after_share": after_share,
        "detection_rate": max(refused_share, after_share) if sent else math.nan,
        "time_to_detect_s": (min(detected) - first) if detected and first is not None else None,
        #: the first detection is a refusal event: an upper bound (told once a wall second)
        "time_to_detect_bound": told_s is not None and (flagged_s is None or told_s < flagged_s),
        "deliveries": deliveries,
        "flood_rate_hz": books.get("flood_rate_hz"),
    }
    if honest is not None and "fleet" in honest and "fleet" in result:
        (t, f), (t0, f0) = _per_km(result["fleet"]), _per_km(honest["fleet"])
        out["time_change"] = t / t0 - 1.0 if t0 else math.nan
        out["fuel_change"] = f / f0 - 1.0 if f0 else math.nan
    return out


# ---- the suite ----------------------------------------------------------------------------------
def _classes(text: str) -> list[AttackClass]:
    import argparse

    try:
        return [parse_class(part) for part in text.split(",") if part.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _choices(allowed: Sequence[str]) -> Any:
    import argparse

    def parse(text: str) -> list[str]:
        got = [p.strip() for p in text.split(",") if p.strip()]
        bad = [p for p in got if p not in allowed]
        if bad or not got:
            raise argparse.ArgumentTypeError(f"must be a comma list of {', '.join(allowed)}")
        return got

    return parse


def main(argv: Sequence[str] | None = None, prog: str = "platoon attack-suite") -> int:
    """Run the cases not yet done, write the document, print where it is."""
    from studies.security_doc import write_document
    from tools.cli import ArgumentParser, check_out_dir, seconds, usage_errors

    @usage_errors
    def run(argv: list[str]) -> int:
        parser = ArgumentParser(
            prog=prog,
            description="Every attack class against a running platoon, as insider and "
            "outsider, in lockstep and real time, into docs/security.md (resumable).",
        )
        parser.add_argument("--classes", type=_classes, default=list(AttackClass),
                            help="ids or names, comma-separated (default: all)")  # fmt: skip
        parser.add_argument("--modes", type=_choices(MODES), default=list(MODES),
                            help="lockstep,realtime (default: both)")  # fmt: skip
        parser.add_argument("--kinds", type=_choices(KINDS), default=list(KINDS),
                            help="insider,outsider (default: both)")  # fmt: skip
        parser.add_argument("--scenario", default=SCENARIO, help=f"(default {SCENARIO})")
        parser.add_argument("--start-s", type=seconds(0.0, 3600.0), default=START_S,
                            help=f"sim time the attacks start (default {START_S:g})")  # fmt: skip
        parser.add_argument("--timeout-s", type=seconds(10.0, 36000.0), default=RUN_TIMEOUT_S,
                            help="wall time one run may take")  # fmt: skip
        parser.add_argument("--results", type=Path, default=RESULTS, help="JSON per run")
        parser.add_argument("--out", type=Path, default=Path("docs"), help="security.md here")
        parser.add_argument("--fresh", action="store_true", help="run every case again")
        parser.add_argument("--doc-only", action="store_true", help="only write the document")
        parser.add_argument(
            "--reextract", action="store_true", help="the figures again from the runs kept"
        )
        args = parser.parse_args(argv)
        out, results = check_out_dir(args.out), check_out_dir(args.results, "--results")
        target = target_of(args.scenario)
        setup = {"scenario": args.scenario, "target": target, "start_s": args.start_s}
        todo = cases(args.modes, args.classes, args.kinds)
        results.mkdir(parents=True, exist_ok=True)
        started = time.perf_counter()
        failed = 0
        for n, case in enumerate(todo, start=1):
            path = results / f"{case.key}.json"
            kept = json.loads(path.read_text()) if path.exists() else None
            if args.reextract and kept is not None and Path(kept.get("run_dir", "")).is_dir():
                kept.update(extract(Path(kept["run_dir"])))
                _write(path, kept)
                continue
            done = kept is not None and kept.get("setup") == setup and "error" not in kept
            if args.doc_only or args.reextract or (done and not args.fresh):
                continue
            print(f"[{n}/{len(todo)}] {case.label} ...", flush=True)
            got = run_case(case, target, results / "runs", start_s=args.start_s,
                           scenario=args.scenario, timeout_s=args.timeout_s)  # fmt: skip
            got.update({"setup": setup, "mode": case.mode, "kind": case.kind,
                        "class": None if case.attack is None else case.attack.value})  # fmt: skip
            _write(path, got)
            print(f"[{n}/{len(todo)}] {case.label}: {progress(got)}", flush=True)
            failed = failed + 1 if "error" in got else 0
            if failed >= MAX_FAILURES:  # the tree is broken, not the case: stop, resume later
                print(f"{prog}: the last {failed} runs failed; stopping (run again to resume)")
                break
        doc = write_document(results, out, setup, time.perf_counter() - started)
        print(f"document: {doc}")
        return 0

    return run(list(sys.argv[1:] if argv is None else argv))


def _write(path: Path, result: dict[str, Any]) -> None:
    """A result, whole or not at all (renamed into place)."""
    staging = path.with_suffix(".json.partial")
    staging.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    staging.rename(path)


def progress(result: dict[str, Any]) -> str:
    """One run in a few words (the progress line)."""
    if "error" in result:
        return f"FAILED: {result['error']}"
    books = result.get("attack") or {}
    refused = sum(result.get("rejected", {}).values())
    return (
        f"{books.get('total', 0)} sent, {refused} refused, "
        f"{len(result.get('misbehaviour') or [])} detections, {result['collisions']} collisions, "
        f"{len(result.get('takeovers') or [])} takeovers ({result.get('launcher_wall_s')} s)"
    )


if __name__ == "__main__":
    sys.exit(main())
