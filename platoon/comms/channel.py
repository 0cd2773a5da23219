"""The V2V channel at the receiver: which beacons arrive, and when (seeded, deterministic).

Every CAV states its position every step (the world and the recorder take it as the vehicle's
report); the radio is modelled where a beacon is received. A beacon of sender s at step j
reaches receiver r when all of these hold, each a pure function of (seed, s, r, j):
- it was transmitted: (j + s) mod P = 0, P = round(1 / (rate_hz dt)) (senders staggered);
- the receiver is in range: |x_s(j) - x_r(j)| <= range_m;
- it is not lost: u < p, with p = `loss` in the good state and `burst_loss` in the bad state of
  the receiver's Gilbert-Elliott chain (good -> bad with `burst_enter` per step, bad -> good
  with `burst_exit`: fading and interference hit everything a receiver hears in a bad spell);
- its latency has passed: ceil((latency_s + jitter_s u') / dt) <= k - j at step k.
u, u' are `draw`s: a counter-based hash, so lockstep nodes and the embedded engine draw the same
numbers in any order. The defaults are the perfect channel at 10 Hz (ETSI EN 302 637-2's CAM
rates are 1-10 Hz; v2x.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: Streams of `draw`: one per kind of random decision, so they never share numbers.
LOSS, LATENCY, BURST, RADAR_GAP, RADAR_SPEED = 1, 2, 3, 4, 5
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_BURST_BITS = 62  #: steps of a receiver's burst history kept (a window is never longer)


def _mix(z: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """splitmix64's finaliser (Steele, Lea and Flood 2014): a bijection that scrambles bits."""
    z = z + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


def draw(seed: int, stream: int, a: ArrayLike, b: ArrayLike, c: ArrayLike) -> FloatArray:
    """A uniform number in [0, 1) per (seed, stream, a, b, c), elementwise over the arrays."""
    with np.errstate(over="ignore"):
        h = _mix(np.full(1, (seed << 8) ^ stream, np.uint64))
        for key in (a, b, c):
            h = _mix(h ^ np.asarray(key, dtype=np.int64).astype(np.uint64))
    return np.asarray((h >> np.uint64(11)).astype(np.float64) * 2.0**-53, dtype=np.float64)


@dataclass(frozen=True)
class Channel:
    """The radio between CAVs, as the scenario's `channel:` section gives it."""

    rate_hz: float = 10.0  #: beacons per second each CAV transmits (1-10 Hz)
    range_m: float = math.inf  #: farthest sender a receiver hears
    latency_s: float = 0.0  #: fixed one-way latency
    jitter_s: float = 0.0  #: extra latency, uniform in [0, jitter_s]
    loss: float = 0.0  #: Bernoulli drop probability (the good state of the burst chain)
    burst_enter: float = 0.0  #: Gilbert-Elliott: P(good -> bad) per step; 0: no bursts
    burst_exit: float = 1.0  #: Gilbert-Elliott: P(bad -> good) per step
    burst_loss: float = 1.0  #: drop probability in the bad state

    def period_steps(self, step_s: float) -> int:
        """Steps between two beacons of one sender: the nearest whole number, a tie to the
        longer period (4 Hz at 0.1 s steps: 3 steps, 3.3 Hz)."""
        return max(1, math.floor(1.0 / (self.rate_hz * step_s) + 0.5))

    def perfect(self, step_s: float) -> bool:
        """Every beacon of every step arrives at once: the channel changes nothing."""
        return (
            self.period_steps(step_s) == 1
            and self.range_m == math.inf
            and self.latency_s == 0.0
            and self.jitter_s == 0.0
            and self.loss == 0.0
            and self.burst_enter == 0.0
        )

    def transmitted(self, sender_id: IntArray, step: IntArray | int, step_s: float) -> BoolArray:
        """The sender's radio sent its beacon of `step` (staggered by id)."""
        period = self.period_steps(step_s)
        sent: BoolArray = (np.asarray(step) + sender_id) % period == 0
        return sent

    def advance_burst(
        self, seed: int, receiver_id: IntArray, step: int, bad_bits: IntArray
    ) -> IntArray:
        """Each receiver's burst history moved on to `step`: bit d is 1 if it was in the bad
        state d steps ago (a new receiver starts good, bits 0)."""
        if self.burst_enter == 0.0:
            return bad_bits
        was_bad = (bad_bits & 1) == 1
        u = draw(seed, BURST, receiver_id, step, 0)
        bad = np.where(was_bad, u >= self.burst_exit, u < self.burst_enter)
        shifted = (bad_bits << 1) & ((1 << _BURST_BITS) - 1)
        return np.asarray(shifted | bad.astype(np.int64), dtype=np.int64)

    def arrives(
        self,
        seed: int,
        step_s: float,
        sender_id: IntArray,
        receiver_id: IntArray,
        sent_step: IntArray,
        distance_m: FloatArray,
        bad_bits: IntArray,
        now_step: int | None = None,
    ) -> BoolArray:
        """The beacon of `sent_step` reaches the receiver (by `now_step`, if given: its
        latency has passed). `bad_bits` is the receiver's burst history at the current step."""
        sent = self.transmitted(sender_id, sent_step, step_s) & (distance_m <= self.range_m)
        if self.loss > 0.0 or self.burst_enter > 0.0:
            age = (0 if now_step is None else now_step) - sent_step
            bad = ((bad_bits >> np.clip(age, 0, _BURST_BITS - 1)) & 1) == 1
            p = np.where(bad, self.burst_loss, self.loss)
            sent &= draw(seed, LOSS, sender_id, receiver_id, sent_step) >= p
        if now_step is not None and (self.latency_s > 0.0 or self.jitter_s > 0.0):
            sent &= self.latency_steps(seed, step_s, sender_id, receiver_id, sent_step) <= (
                now_step - sent_step
            )
        return sent

    def latency_steps(
        self,
        seed: int,
        step_s: float,
        sender_id: IntArray,
        receiver_id: IntArray,
        sent_step: IntArray,
    ) -> IntArray:
        """Whole steps before the beacon can be used (0: in the step it describes)."""
        u = draw(seed, LATENCY, sender_id, receiver_id, sent_step)
        latency = (self.latency_s + self.jitter_s * u) / step_s
        return np.asarray(np.ceil(latency - 1e-9), dtype=np.int64)


#: How a CAV node prints its radio's books when its vehicle leaves the road (one JSON line).
V2V_BOOKS_PREFIX = "platoon-v2v-books: "


@dataclass
class V2vCounts:
    """What the radio did on the links the CAVs needed (the vehicle ahead): each beacon once."""

    sent: int = 0  #: beacons transmitted to a receiver that needed them
    delivered: int = 0  #: of those, received (in range, not lost; latency aside)
    dropped: int = 0  #: of those, lost or out of range
    #: ages (steps) of the beacons control used: age -> count
    age_steps: dict[int, int] = field(default_factory=dict)
    #: beacons a receiver refused, by reason (`platoon.agents.screening`)
    rejected: dict[str, int] = field(default_factory=dict)

    def add(self, sent: int, delivered: int, ages: IntArray) -> None:
        """Book one step's beacons and the ages of those used."""
        self.sent += sent
        self.delivered += delivered
        self.dropped += sent - delivered
        for age, count in zip(*np.unique(ages, return_counts=True), strict=True):
            self.age_steps[int(age)] = self.age_steps.get(int(age), 0) + int(count)

    def merge(self, other: V2vCounts) -> None:
        """Add another receiver's books (a run's CAV nodes, each counting its own)."""
        self.sent += other.sent
        self.delivered += other.delivered
        self.dropped += other.dropped
        for age, count in other.age_steps.items():
            self.age_steps[age] = self.age_steps.get(age, 0) + count
        for why, count in other.rejected.items():
            self.rejected[why] = self.rejected.get(why, 0) + count

    def to_json(self, vehicle_id: int) -> dict[str, object]:
        """One receiver's books as a CAV node prints them (`V2V_BOOKS_PREFIX`)."""
        return {
            "vehicle_id": vehicle_id,
            "sent": self.sent,
            "delivered": self.delivered,
            "dropped": self.dropped,
            "age_steps": {str(k): v for k, v in sorted(self.age_steps.items())},
            "rejected": dict(sorted(self.rejected.items())),
        }

    @classmethod
    def from_json(cls, data: dict[str, object]) -> V2vCounts:
        """Books printed by `to_json` (ValueError, KeyError or TypeError if malformed)."""
        ages = data["age_steps"]
        if not isinstance(ages, dict):
            raise TypeError("age_steps must be a mapping")
        counts = {int(k): int(v) for k, v in ages.items()}
        refused = data.get("rejected", {})
        if not isinstance(refused, dict):
            raise TypeError("rejected must be a mapping")
        sent, delivered, dropped = (int(str(data[k])) for k in ("sent", "delivered", "dropped"))
        return cls(sent, delivered, dropped, counts, {str(k): int(v) for k, v in refused.items()})

    def summary(self, step_s: float) -> dict[str, object]:
        """summary.json's `v2v`: counts and the beacon age at use (median, p99), s."""
        ages = np.repeat(
            np.array(list(self.age_steps), np.float64),
            np.array(list(self.age_steps.values()), np.int64),
        )
        age = (
            {
                "median": round(float(np.median(ages)) * step_s, 9),
                "p99": round(float(np.percentile(ages, 99)) * step_s, 9),
                "samples": int(ages.size),
            }
            if ages.size
            else None
        )
        return {
            "sent": self.sent,
            "delivered": self.delivered,
            "dropped": self.dropped,
            "age_at_use_s": age,
            "rejected": dict(sorted(self.rejected.items())),
        }
