"""The radar of a CAV: the vehicle ahead's gap and speed with bounded, seeded noise.

The world measures (`reading`); the vehicle acts on the worst case the reading allows
(`worst_case`: the true spacing and speed ahead are at least that), which keeps the
no-collision guard's proof (`platoon.behaviour.guard`) valid under noise. The noise is uniform
in [-b, b] per (seed, vehicle, step), so the embedded engine and the world node draw the same.
The tracker's estimate of the ahead vehicle's acceleration is passed through as it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from platoon.behaviour.guard import FAR_SPACING_M
from platoon.comms.channel import RADAR_GAP, RADAR_SPEED, FloatArray, IntArray, draw


@dataclass(frozen=True)
class Radar:
    """Noise bounds of the scenario's `radar:` section (0: a perfect sensor)."""

    gap_noise_m: float = 0.0  #: half-width of the uniform error on gap and spacing
    speed_noise_mps: float = 0.0  #: half-width of the uniform error on the speed ahead

    @property
    def perfect(self) -> bool:
        """Readings are the truth."""
        return self.gap_noise_m == 0.0 and self.speed_noise_mps == 0.0

    def reading(
        self,
        seed: int,
        vehicle_id: IntArray,
        step: int,
        spacing_m: FloatArray,
        ahead_speed_mps: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """What the radar reports: (spacing, speed ahead) with the noise (none where nothing
        is ahead: FAR_SPACING_M stays)."""
        if self.perfect:
            return spacing_m, ahead_speed_mps
        seen = spacing_m < FAR_SPACING_M
        e_gap = (2.0 * draw(seed, RADAR_GAP, vehicle_id, step, 0) - 1.0) * self.gap_noise_m
        e_v = (2.0 * draw(seed, RADAR_SPEED, vehicle_id, step, 0) - 1.0) * self.speed_noise_mps
        spacing = np.where(seen, spacing_m + e_gap, spacing_m)
        speed = np.where(seen, np.maximum(ahead_speed_mps + e_v, 0.0), ahead_speed_mps)
        return spacing, speed

    def worst_case(
        self, spacing_m: FloatArray, ahead_speed_mps: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """The smallest spacing and speed ahead a reading allows (the truth is at least this)."""
        if self.perfect:
            return spacing_m, ahead_speed_mps
        seen = spacing_m < FAR_SPACING_M
        spacing = np.where(seen, spacing_m - self.gap_noise_m, spacing_m)
        speed = np.where(
            seen, np.maximum(ahead_speed_mps - self.speed_noise_mps, 0.0), ahead_speed_mps
        )
        return spacing, speed
