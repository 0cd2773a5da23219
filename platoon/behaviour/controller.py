"""The longitudinal controller: a Protocol, and the paper's constant-time-gap law (eqs 11-14).

A controller gives the acceleration a platoon follower or joiner asks for; `MotionPlanner` then
bounds it (eqs 5-10, the no-collision guard). A user's own law implements
`LongitudinalController` and is registered in `CONTROLLERS` under the name a scenario gives as
`controller.law`; nothing else changes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from platoon.model.dynamics import FloatArray
from platoon.model.params import Model


def spacing_error_m(
    spacing_m: ArrayLike, speed_mps: ArrayLike, jam_spacing_m: float, time_gap_s: ArrayLike
) -> FloatArray:
    """Eq 11: e_n = (x_{n-1} - x_n - s_j) - h_des v_n (`time_gap_s` per vehicle or one)."""
    return (
        np.asarray(spacing_m, dtype=np.float64)
        - jam_spacing_m
        - np.asarray(time_gap_s, dtype=np.float64) * np.asarray(speed_mps, dtype=np.float64)
    )


class LongitudinalController(Protocol):
    """What a platooning controller decides: the acceleration each member asks for."""

    @property
    def time_gap_s(self) -> float:
        """h_des, the desired time gap; the spacing error is measured against it."""
        ...

    def accel_mps2(
        self,
        spacing_m: FloatArray,
        speed_mps: FloatArray,
        ahead_speed_mps: FloatArray,
        ahead_accel_mps2: FloatArray,
    ) -> FloatArray:
        """Unbounded acceleration from the spacing (front to front) and the vehicle ahead."""
        ...


@dataclass(frozen=True)
class TimeGapController:
    """Eq 13 corrected: a_n = (lambda e_n + v_{n-1} - v_n) / h_des (models.md s1).

    From e' = (v_{n-1} - v_n) - h a_n = -lambda e; the paper's -lambda e makes e grow as
    e^{+lambda t}.
    """

    time_gap_s: float  #: h_des
    gain_per_s: float  #: lambda > 0
    jam_spacing_m: float  #: s_j

    @classmethod
    def from_model(cls, model: Model) -> TimeGapController:
        """The law with the model's controller parameters."""
        ctrl = model.controller
        return cls(ctrl.time_gap_s, ctrl.gain_per_s, model.road.jam_spacing_m)

    def accel_mps2(
        self,
        spacing_m: FloatArray,
        speed_mps: FloatArray,
        ahead_speed_mps: FloatArray,
        ahead_accel_mps2: FloatArray,
    ) -> FloatArray:
        """Eq 13 (the acceleration of the vehicle ahead is not used)."""
        e = spacing_error_m(spacing_m, speed_mps, self.jam_spacing_m, self.time_gap_s)
        return (self.gain_per_s * e + ahead_speed_mps - speed_mps) / self.time_gap_s


#: Controllers by the name a scenario uses (`controller.law`).
CONTROLLERS: Mapping[str, Callable[[Model], LongitudinalController]] = MappingProxyType(
    {"time_gap": TimeGapController.from_model}
)
