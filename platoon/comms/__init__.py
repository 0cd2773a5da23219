"""The radio and the radar as the receiving vehicle sees them: seeded, deterministic, ROS-free.

`channel` decides, for every beacon a CAV needs, whether and when it arrives (rate, range,
latency, Bernoulli and Gilbert-Elliott loss); `radar` measures the vehicle ahead with bounded
noise. The embedded engine and every CAV node call the same functions on the same inputs, so a
lockstep run with a lossy channel still equals the embedded one.
"""

from platoon.comms.channel import Channel, V2vCounts, draw
from platoon.comms.radar import Radar

__all__ = ["Channel", "Radar", "V2vCounts", "draw"]
