"""Beacons screened at every receiver before they count: on whose topic they came, for which step.

A beacon must come on its sender's own topic (`/vehicle_<id>/beacon`) and may describe at most
the next step or two: a node that is not the vehicle cannot speak for it on another topic, and a
beacon "from the future" (step 2^64 - 1) cannot make a receiver ignore the vehicle's real ones.
Malformed messages (NaN, out-of-range fields) are refused by the channel table's converter.
Every refusal is counted by reason, for summary.json (`v2v.rejected`); this is not
authentication (signed beacons are the next step, `platoon.security`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from platoon.types import Beacon

#: How far past the receiver's current step a beacon may be (a CAV answers step k with k + 1).
MAX_STEPS_AHEAD = 2


class Refusal(StrEnum):
    """Why a receiver refused a beacon (the keys of `v2v.rejected`)."""

    MALFORMED = "malformed"  #: the converter refused it (NaN, out of range, truncated)
    WRONG_TOPIC = "wrong_topic"  #: it claims another vehicle than the topic's
    FUTURE_STEP = "future_step"  #: it describes a step more than MAX_STEPS_AHEAD ahead
    OLD_STEP = "old_step"  #: lockstep: a signed state for a step its sender already reported
    IMPLAUSIBLE = "implausible"  #: the world's referee: not a state the vehicle can reach
    EQUIVOCATION = "equivocation"  #: a second, different signed state for one step


@dataclass
class BeaconScreen:
    """One receiver's screen and its counts."""

    refused: dict[str, int] = field(default_factory=dict)

    def refuse(self, why: Refusal) -> None:
        """Count one refusal."""
        self.refused[why.value] = self.refused.get(why.value, 0) + 1

    def admits(self, beacon: Beacon, topic_vehicle_id: int, current_step: int | None) -> bool:
        """`beacon` came on `topic_vehicle_id`'s topic; the receiver is at `current_step`
        (None: not yet stepping). Counted if refused."""
        if beacon.vehicle_id != topic_vehicle_id:
            self.refuse(Refusal.WRONG_TOPIC)
            return False
        if current_step is not None and beacon.step > current_step + MAX_STEPS_AHEAD:
            self.refuse(Refusal.FUTURE_STEP)
            return False
        return True


@dataclass
class RateLimit:
    """A token bucket per stream (a topic): at most `burst` messages at once and `per_s` a
    second after that, so a flood on one topic costs its receivers a counter, not a signature
    check each. The clock is the caller's (sim time in lockstep, where a step is the unit of
    work; the monotonic clock in real time). Memory: one entry per stream, and streams are the
    receiver's own subscriptions."""

    per_s: float
    burst: float
    _tokens: dict[str, tuple[float, float]] = field(default_factory=dict)  #: (tokens, at)

    def allows(self, stream: str, now_s: float) -> bool:
        """Take a token of `stream` at `now_s`; False (refuse) if there is none left."""
        tokens, at = self._tokens.get(stream, (self.burst, now_s))
        tokens = min(self.burst, tokens + max(now_s - at, 0.0) * self.per_s)
        if tokens < 1.0:
            self._tokens[stream] = (tokens, max(now_s, at))
            return False
        self._tokens[stream] = (tokens - 1.0, max(now_s, at))
        return True
