"""A CAV's radio in real time: the channel model applied to beacons as they arrive.

Lockstep CAVs and the embedded engine apply the channel in `perceive` (steps); a real-time CAV
applies the same draws when a beacon arrives (drop: not transmitted at the rate, out of range,
lost to the Bernoulli or burst draw) and holds a kept beacon for its latency on the wall clock
before use. Only the vehicle ahead's beacons are received (its own topic).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from platoon.comms.channel import LATENCY, Channel, V2vCounts, draw
from platoon.types import Beacon


@dataclass
class RealtimeRadio:
    """The beacons one CAV has received and may use, by sender."""

    vehicle_id: int
    channel: Channel
    seed: int
    step_s: float
    counts: V2vCounts = field(default_factory=V2vCounts)
    burst_bits: int = 0
    _queue: dict[int, deque[tuple[float, Beacon]]] = field(default_factory=dict)

    def tick(self, step: int) -> None:
        """Move the receiver's burst chain on to `step` (once per control step)."""
        bits = np.array([self.burst_bits], np.int64)
        me = np.array([self.vehicle_id], np.int64)
        self.burst_bits = int(self.channel.advance_burst(self.seed, me, step, bits)[0])

    def receive(self, beacon: Beacon, now_wall_s: float, own_position_m: float) -> bool:
        """A beacon of the vehicle ahead came in: kept (for use after its latency) or dropped."""
        if beacon.seq == 0:
            return False
        ch, me = self.channel, np.array([self.vehicle_id], np.int64)
        sender, step = np.array([beacon.vehicle_id], np.int64), np.array([beacon.step], np.int64)
        if not bool(ch.transmitted(sender, step, self.step_s)[0]):
            return False  # its radio sends only at the rate; this state was not on the air
        distance = np.array([abs(beacon.position_m - own_position_m)])
        bits = np.array([self.burst_bits], np.int64)
        kept = bool(ch.arrives(self.seed, self.step_s, sender, me, step, distance, bits)[0])
        self.counts.add(1, int(kept), np.zeros(0, np.int64))
        if kept:
            u = float(draw(self.seed, LATENCY, sender, me, step)[0])
            usable = now_wall_s + ch.latency_s + ch.jitter_s * u
            self._queue.setdefault(beacon.vehicle_id, deque(maxlen=64)).append((usable, beacon))
        return kept

    def newest(self, sender_id: int, now_wall_s: float) -> Beacon | None:
        """The newest beacon of `sender_id` whose latency has passed."""
        usable = [b for t, b in self._queue.get(sender_id, ()) if t <= now_wall_s]
        return max(usable, key=lambda b: b.step) if usable else None

    def forget(self, keep: set[int]) -> None:
        """Drop the queues of senders no longer needed."""
        for sender in [s for s in self._queue if s not in keep]:
            del self._queue[sender]
