"""`platoon attack-suite`'s document: docs/security.md from the results of every run kept."""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from platoon.attacks import AttackClass, Parameters
from studies.security import KINDS, MODES, measures

DEFINITIONS = """\
- **sent**: the messages the attacker published after `--start-s` (its own books, the
  `attack:` line it prints at exit): forged beacons in the target's name, replayed captures,
  Sybil beacons, flood messages.
- **refused**: refusals at every verifying receiver (summary.json `v2v.rejected`: the world's
  and the CAVs' books, by reason) beyond those of the honest run of the same mode (its false
  alarms), reason by reason.
- **deliveries**: for each message, the nodes subscribed to its topic that may verify it
  (every subscriber but the recorder and the attacker: the world, which takes every planned
  CAV's beacons, and the CAV behind the vehicle the message claims to be, typically 2; none
  for a Sybil identity nobody listens to), counted by the attacker from the ROS graph at most
  a second before it sent the message, summed.
- **refused share** = min(1, refused / deliveries); 1: every receiver refused every message.
  A receiver that drops a message without verifying it (a step it has already passed) refuses
  nothing, so it counts as not refused. In lockstep, an insider's lie that the world takes
  first makes it refuse the genuine beacon that follows instead (equivocation): one refusal of
  the pair either way.
- **sent after detection**: the share of the messages sent in the sim seconds from the first
  detection of the sender on (a `misbehaviour` entry of summary.json whose suspect is the
  target or one of the Sybil identities: a CAV distrusting its predecessor, or the world
  seeing two signed beacons for one step), when the system knows the sender lies.
- **detection rate** = max(refused share, sent after detection): a lower bound of the share of
  forged messages that were refused or sent by a sender already detected.
- **time to detect**: from the attacker's first message (sim time) to the first of: a world
  REJECTED event (/world/events) with a reason the attack added, or the first detection of the
  sender. The world tells its refusals at most once a second of wall time, which is several
  seconds of sim time in a lockstep run (`<=`: the figure came from such an event, an upper
  bound); a detection is exact to the step.
- **collisions**, **takeovers**: summary.json's (a takeover: the driver took the vehicle over,
  in lockstep when its CAV gave no plausible beacon within 10 s of wall time); takeovers before
  the attack began are counted apart (`+n before`): on this shared 2-core machine they are
  stalls of an overloaded host, not the attack. Every takeover's reason is listed below.
- **time / fuel**: the fleet's vehicle-seconds per vehicle-km and litres per 100 vehicle-km,
  summed over /world/state (the run ends before anyone leaves the road, so there are no trips),
  as a change from the honest run of the same mode.
"""

CLASS_NOTES = {
    1: "a position drawn once over the road, for good",
    2: "the true position plus one draw of 56-84 m, ahead",
    3: "a position drawn over the road at every beacon",
    4: "the true position plus up to +-35 m, drawn at every beacon",
    5: "a speed drawn once from 0-40 m/s",
    6: "the true speed plus one draw of 5.6-8.4 m/s",
    7: "a speed drawn from 0-40 m/s at every beacon",
    8: "the true speed +- 5.6-8.4 m/s at every beacon (never below 0)",
    9: "with probability 0.01 per beacon it starts: the position of then, standing, for good",
    10: "the state of a random other vehicle on the road at every beacon",
    11: "the target's own beacons of 1 s before (an outsider: the very messages, signatures "
    "and all; an insider: their content signed anew)",
    12: "the target's true state of 5 beacons before, as the current one",
    13: "the true state, flooded at 5000 messages per wall second",
    14: "random positions and speeds, flooded",
    15: "random other vehicles' states, flooded",
    16: "5 ghosts in a column behind the target (vehicle length + 5 m apart): the ids of the "
    "vehicles behind it, nearest first, then unused ids",
    18: "random states, flooded, the target and its 5 Sybil identities in turn",
    19: "random other vehicles' states, flooded, the target and its Sybils in turn",
}


def _num(value: float | None, fmt: str = "{:.2f}") -> str:
    if value is None or math.isnan(value):
        return "-"
    return fmt.format(value)


def _pct(value: float | None) -> str:
    return _num(value if value is None else 100.0 * value, "{:+.1f} %")


def _load(results: Path) -> dict[str, dict[str, Any]]:
    out = {}
    for path in sorted(results.glob("*.json")):
        try:
            out[path.stem] = json.loads(path.read_text())
        except ValueError:
            continue
    return out


def _row(result: dict[str, Any], honest: dict[str, Any] | None) -> str:
    cls = AttackClass(result["class"])
    head = f"| {cls.value} {cls.title} | {result['kind']} "
    if "error" in result:
        return head + f"| did not run: {result['error'][:120]} |" + " |" * 10
    m = measures(result, honest)
    sent = str(m["sent"])
    if m["flood_rate_hz"]:
        sent += f" ({m['flood_rate_hz']:.0f}/s)"
    reasons = ", ".join(f"{r} {n}" for r, n in m["reasons"].items()) or "none"
    ttd = _num(m["time_to_detect_s"], "<= {:.1f} s" if m["time_to_detect_bound"] else "{:.1f} s")
    return (
        head + f"| {sent} | {m['deliveries']} | {m['refused']}: {reasons} "
        f"| {_pct(m['refused_share'])[1:]} "
        f"| {_pct(m['after_share'])[1:]} | **{_pct(m['detection_rate'])[1:]}** | {ttd} "
        f"| {result['collisions']} | {_takeovers(result)} "
        f"| {_pct(m.get('time_change'))} | {_pct(m.get('fuel_change'))} |"
    )


def _summary(found: dict[str, dict[str, Any]]) -> list[str]:
    """Per mode: where the attacks hurt (collisions) and what went undetected."""
    out = []
    for mode in MODES:
        honest = found.get(f"{mode}-honest")
        rows = [r for r in found.values() if r.get("mode") == mode and r.get("class")]
        ran = [r for r in rows if "error" not in r]
        if not rows:
            continue

        def name(r: dict[str, Any]) -> str:
            return f"{AttackClass(r['class']).title} {r['kind']}"

        hurt = [f"{name(r)} ({r['collisions']})" for r in ran if r["collisions"]]
        missed = [
            f"{name(r)} ({_pct(m['detection_rate'])[1:]})"
            for r in ran
            if (m := measures(r, honest))["detection_rate"] < 0.9
        ]
        out.append(
            f"- {mode}: {len(ran)} of {len(rows)} attack runs done; collisions in "
            f"{', '.join(hurt) or 'none'}; detection rate below 90 % in "
            f"{', '.join(missed) or 'none'}."
        )
    out.append(
        "- The DoS rows flood from a process on the same 2-core host as every node: the flood "
        "takes the receivers' CPU as well as their network, so what it does here bounds from "
        "above what a flood of that rate over a radio would do to on-board computers of their "
        "own."
    )
    return out


def _noise(rows: list[dict[str, Any]], honest: dict[str, Any] | None) -> str:
    """How far the costs move without any effect of the attack: the outsider runs of the
    per-step classes whose every message was refused (their lies never reached a controller)."""
    inert = []
    for r in rows:
        if r["kind"] != "outsider" or AttackClass(r["class"]).flood or "error" in r:
            continue
        m = measures(r, honest)
        if m["refused_share"] >= 0.99 and "time_change" in m:
            inert.append((m["time_change"], m["fuel_change"]))
    if not inert:
        return "Run-to-run noise: no inert run to tell it."
    t, f = [x for x, _ in inert], [y for _, y in inert]
    return (
        f"Run-to-run noise: in the {len(inert)} outsider runs above whose every message was "
        f"refused (no lie reached a controller), time/km moved {_pct(min(t))} to {_pct(max(t))} "
        f"and fuel/km {_pct(min(f))} to {_pct(max(f))} from the honest run: a cost within that "
        "band is not the attack's."
    )


def _takeovers(result: dict[str, Any]) -> str:
    """`n`, or `n (+k before)` with k taken over before the attack's first message."""
    events = result.get("takeover_events")
    if events is None:
        return str(len(result.get("takeovers") or []))
    first = (result.get("attack") or {}).get("first_s")
    before = sum(1 for t, _, _ in events if first is None or t < first)
    return f"{len(events) - before}" + (f" (+{before} before)" if before else "")


def _takeover_lines(found: dict[str, dict[str, Any]]) -> list[str]:
    """Every takeover of every run, with the world's reason."""
    out = []
    for key, result in sorted(found.items()):
        for t, vid, why in result.get("takeover_events") or []:
            out.append(f"- `{key}`: vehicle {vid} at {t:g} s: {why}")
    return out or ["- none"]


def _honest_line(mode: str, honest: dict[str, Any] | None) -> str:
    if honest is None:
        return f"- {mode}: not run."
    if "error" in honest:
        return f"- {mode}: did not run ({honest['error'][:200]})."
    refusals = ", ".join(f"{r} {n}" for r, n in sorted(honest["rejected"].items())) or "none"
    flagged = honest.get("misbehaviour") or []
    who = ", ".join(f"{m['suspect']} by {m['reporter'] or 'the world'} at {m['t_s']:g} s"
                    for m in flagged[:5])  # fmt: skip
    return (
        f"- {mode}: refusals {refusals}; detections {len(flagged)}"
        + (f" ({who})" if who else "")
        + f"; {honest['collisions']} collisions, {len(honest.get('takeovers') or [])} "
        f"takeovers; signed: {'yes' if honest.get('signed') else 'no'}; "
        f"{honest.get('wall_time_s') or 0:.1f} s wall for {honest.get('duration_s')} s."
    )


def write_document(results: Path, out: Path, setup: dict[str, Any], wall_s: float) -> Path:
    """docs/security.md from every result in `results` (whatever has run so far)."""
    found = _load(results)
    runs_s = sum(r.get("launcher_wall_s") or 0.0 for r in found.values())
    p = Parameters()
    lines = [
        "# Attacks on the V2V beacons",
        "",
        "Generated by `platoon attack-suite` (`studies/security.py`; do not edit by hand) on "
        f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC from {len(found)} runs kept in "
        f"`{results}` (the runs took {runs_s / 60:.0f} min of wall time on a shared 2-core "
        f"machine; this pass {wall_s / 60:.0f} min). Regenerate: "
        "`./dev exec platoon attack-suite` (resumes; `--fresh` reruns everything; "
        "`--doc-only` rewrites this file from the results).",
        "",
        f'Each run is `platoon run {setup["scenario"]} --mode M --attack "--class C --target '
        f'{setup["target"]} --insider|--outsider --start-s {setup["start_s"]:g}"`: '
        f"`platoon attack` (`nodes/attacker.py`) joins the run's DDS domain and, from "
        f"{setup['start_s']:g} s of sim time on, lies in the name of vehicle {setup['target']}, "
        "a CAV with CAVs ahead and behind, as F2MD's attack classes (VeReMi extension, Kamel "
        "et al. 2020; `platoon/attacks.py`) do, on the lane's one axis. It reads /world/state "
        "for the step the receivers are at and the target's true state, and sends the forged "
        "beacon for step k + 1 as soon as the state of step k arrives, ahead of the target's "
        "own. **Outsider**: no key of the run; it signs with a key of an authority of its own "
        "(the certificate it attaches about once a second is refused as `bad_certificate`, "
        "the other messages as `unknown_signer`). **Insider**: holds the target's key and signs "
        "validly, so only plausibility checks can stop it.",
        "",
        "## Summary",
        "",
        *_summary(found),
        "",
        "## Definitions",
        "",
        DEFINITIONS,
        "## False alarms (the honest runs)",
        "",
        *[_honest_line(mode, found.get(f"{mode}-honest")) for mode in MODES],
        "",
    ]
    for mode in MODES:
        honest = found.get(f"{mode}-honest")
        rows = [r for k, r in sorted(found.items()) if r.get("mode") == mode and r.get("class")]
        if not rows:
            continue
        rows.sort(key=lambda r: (r["class"], KINDS.index(r["kind"])))
        lines += [
            f"## {mode.capitalize()}",
            "",
            "| class | attacker | sent | deliveries | refused: by reason | refused share "
            "| sent after detection | detection rate | time to detect | collisions | takeovers "
            "| time/km | fuel/km |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
            *[_row(r, honest) for r in rows],
            "",
            _noise(rows, honest),
            "",
        ]
    lines += ["## Takeovers", "", *_takeover_lines(found), ""]
    lines += [
        "## The classes",
        "",
        f"Parameters (`platoon.attacks.Parameters`, F2MD's `F2MDParameters.h` where it has "
        f"one): the road's length for F2MD's map extent; position offset {p.pos_offset_m:g} m, "
        f"speeds up to {p.max_speed_mps:g} m/s, speed offset {p.speed_offset_mps:g} m/s, stop "
        f"probability {p.stop_probability:g} per beacon, delay {p.delay_beacons} beacons, "
        f"replay lag {p.replay_lag_s:g} s (ours), {p.sybils} Sybils {p.sybil_gap_m:g} m apart, "
        f"DoS {p.dos_rate_hz:g} messages/s (ours; F2MD: 4 x the beacon rate).",
        "",
        *[f"- {c.value} **{c.title}**: {CLASS_NOTES[c.value]}." for c in AttackClass],
        "",
        "Not covered: 17 DataReplaySybil (replaying a vehicle's signed messages under other "
        "identities changes what was signed: GridSybil with old states); attackers that are "
        "not CAVs of the run (every insider here speaks for a CAV that also runs honestly, so "
        "its lies compete with the genuine beacons rather than replacing them); one seed, one "
        "target and one scenario.",
        "",
    ]
    out.mkdir(parents=True, exist_ok=True)
    doc = out / "security.md"
    doc.write_text("\n".join(lines))
    return doc
