"""The world's books of distrust: which messages it refused, which senders were suspected of
lying with a valid key, and when to say so in the record (events at a bounded rate)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

REFUSALS_EVERY_S = 1.0  #: at most one REJECTED event per this much wall time, s
SUSPECT_EVERY_S = 5.0  #: a (reporter, suspect) pair is recorded again after this much sim time, s


@dataclass
class SuspicionBooks:
    """Refusal counts already told, and the detections (`misbehaviour` in summary.json)."""

    told: dict[str, int] = field(default_factory=dict)
    told_at_s: float = -float("inf")
    misbehaviour: list[dict[str, Any]] = field(default_factory=list)
    _last: dict[tuple[int, int], float] = field(default_factory=dict)

    def refusals_to_tell(self, counts: dict[str, int], now_s: float) -> str | None:
        """The refusals since the last event as one line ("bad_signature 12, replay 3"), at
        most once per `REFUSALS_EVERY_S` of `now_s` (wall); None when nothing is new or due."""
        if now_s - self.told_at_s < REFUSALS_EVERY_S:
            return None
        self.told_at_s = now_s
        new = {k: n - self.told.get(k, 0) for k, n in counts.items() if n > self.told.get(k, 0)}
        if not new:
            return None
        self.told = dict(counts)
        return "messages refused: " + ", ".join(f"{k} {n}" for k, n in sorted(new.items()))

    def suspect(self, reporter: int, suspect: int, reason: str, time_s: float) -> str | None:
        """Book a detection (reporter 0: the world itself) at sim time `time_s`; the event's
        detail if it is new for the pair within `SUSPECT_EVERY_S`, else None."""
        last = self._last.get((reporter, suspect))
        if last is not None and time_s - last < SUSPECT_EVERY_S:
            return None
        self._last[(reporter, suspect)] = time_s
        self.misbehaviour.append(
            {"t_s": round(time_s, 3), "reporter": reporter, "suspect": suspect, "reason": reason}
        )
        by = "the world" if reporter == 0 else f"vehicle {reporter}"
        return f"{by}: {reason}"
