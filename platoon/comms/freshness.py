"""How fresh a signed message must be at its receiver: the scenario's `security:` section.

C2C-CC Basic System Profile RS_BSP_168 for CAMs: a generation time at most 40 ms ahead of the
receiver's clock and at most 2 s behind it (`platoon.security.Verifier` checks them; the
replay cache keeps the window). Kept apart from the cryptography so the engine's config does not
import it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

MAX_FUTURE_S: Final = 0.040  #: RS_BSP_168: generation time at most this far ahead, s
MAX_AGE_S: Final = 2.0  #: RS_BSP_168 (CAM): generation time at most this old, s


@dataclass(frozen=True)
class Freshness:
    """The receiver's window for generation times, s."""

    max_future_s: float = MAX_FUTURE_S
    max_age_s: float = MAX_AGE_S

    def __post_init__(self) -> None:
        for name in ("max_future_s", "max_age_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 <= value <= 3600):
                raise ValueError(f"{name} must be in 0..3600 s, got {value!r}")
