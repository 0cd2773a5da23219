"""RPA car-following (paper eq 10) with Van Aerde's steady state; collision avoidance (eqs 7-8).

Corrected as in models.md section 1: c2 = v_f (v_f - v_c)^2 / (k_j v_c^2) (the paper prints
(v - v_f)^2), and A = B^2 - 4 c3 (s v_f - c1 v_f - c2) with B = s + c3 v_f - c1 (the paper squares
c1 + c3 v_f - s and then subtracts the wrong term); a_collision is a deceleration (negative).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from platoon.model.dynamics import FloatArray
from platoon.model.params import GRAVITY_MPS2, Road, Vehicle


@dataclass(frozen=True)
class VanAerde:
    """Van Aerde's steady state s(v) = c1 + c2 / (v_f - v) + c3 v, one lane (models.md s1)."""

    free_speed_mps: float
    c1_m: float
    c2_m2ps: float
    c3_s: float

    @classmethod
    def from_road(cls, road: Road, saturation_flow_vps: float | None = None) -> VanAerde:
        """Constants of eq 10 from v_f, v_c, q_c and k_j; q_c may be overridden (models.md s6)."""
        vf, vc, kj = road.free_speed_mps, road.capacity_speed_mps, road.jam_density_vpm
        qc = road.saturation_flow_vps if saturation_flow_vps is None else saturation_flow_vps
        k = vf / (kj * vc * vc)
        c1 = k * (2.0 * vc - vf)
        c2 = k * (vf - vc) ** 2  # corrected: the paper prints (v - v_f)^2
        c3 = 1.0 / qc - k
        if c1 < 0.0 or c3 <= 0.0:
            raise ValueError(
                f"Van Aerde constants invalid (c1={c1:.3f} m, c3={c3:.3f} s): need v_c/v_f >= 0.5 "
                f"and q_c < k_j v_c^2 / v_f"
            )
        return cls(vf, c1, c2, c3)

    def spacing_m(self, speed_mps: ArrayLike) -> FloatArray:
        """Steady-state front-to-front spacing at a speed below v_f."""
        v = np.asarray(speed_mps, dtype=np.float64)
        return self.c1_m + self.c2_m2ps / (self.free_speed_mps - v) + self.c3_s * v

    def speed_mps(self, spacing_m: ArrayLike) -> FloatArray:
        """Eq 10, 2nd line: the steady-state speed at a spacing (the inverse of `spacing_m`).

        Written as 2 (s v_f - c1 v_f - c2) / (B + sqrt(A)), which equals (B - sqrt(A)) / (2 c3)
        but does not cancel catastrophically at large spacings; 0 at or below jam spacing.
        """
        s = np.asarray(spacing_m, dtype=np.float64)
        vf, c1, c2, c3 = self.free_speed_mps, self.c1_m, self.c2_m2ps, self.c3_s
        b = s + c3 * vf - c1
        a = b * b - 4.0 * c3 * (s * vf - c1 * vf - c2)
        v = 2.0 * (s * vf - c1 * vf - c2) / (b + np.sqrt(np.maximum(a, 0.0)))
        return np.clip(v, 0.0, vf)

    def speed_at(self, spacing_m: float) -> float:
        """`speed_mps` of one spacing in Python floats: the same operations in the same order
        (and np.maximum's and np.clip's choices), without numpy's cost per call (the engine's
        entry asks for every lane at every step)."""
        s = spacing_m
        vf, c1, c2, c3 = self.free_speed_mps, self.c1_m, self.c2_m2ps, self.c3_s
        b = s + c3 * vf - c1
        a = b * b - 4.0 * c3 * (s * vf - c1 * vf - c2)
        den = b + math.sqrt(a if a > 0.0 or a != a else 0.0)
        num = 2.0 * (s * vf - c1 * vf - c2)
        v = num / den if den != 0.0 else num * math.copysign(math.inf, den)
        return 0.0 if v < 0.0 else (vf if v > vf else v)


def kinematic_decel_mps2(
    speed_mps: ArrayLike, ahead_speed_mps: ArrayLike, spacing_m: ArrayLike, jam_spacing_m: float
) -> FloatArray:
    """Eq 8: b_kin = max(0, v_n^2 - v_{n-1}^2) / (2 (s - s_j)), the deceleration to match speeds.

    Where s - s_j <= 0 the vehicle is already at jam spacing and the result is +inf (full brake).
    """
    v = np.asarray(speed_mps, dtype=np.float64)
    vl = np.asarray(ahead_speed_mps, dtype=np.float64)
    room = np.asarray(spacing_m, dtype=np.float64) - jam_spacing_m
    closing = np.maximum(v * v - vl * vl, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        b = np.where(room > 0.0, closing / (2.0 * room), np.where(closing > 0.0, np.inf, 0.0))
    return b


def collision_accel_mps2(kinematic_decel: ArrayLike, vehicle: Vehicle, road: Road) -> FloatArray:
    """Eq 7 corrected: a_collision = -b_kin^2 / (b_desired + g G), a deceleration (models.md s1).

    The denominator is kept positive (it would vanish on a grade steeper than -b_desired / g).
    """
    b = np.asarray(kinematic_decel, dtype=np.float64)
    denominator = max(vehicle.desired_decel_mps2 + GRAVITY_MPS2 * road.grade, 1e-3)
    return -(b * b) / denominator


def predicted_spacing_m(
    spacing_m: ArrayLike,
    speed_mps: ArrayLike,
    ahead_speed_mps: ArrayLike,
    ahead_accel_mps2: ArrayLike,
    step_s: float,
) -> FloatArray:
    """Eq 10's s_n(t + dt) = s_n(t) + (v_{n-1} - v_n) dt + a_{n-1} dt^2 / 2."""
    s = np.asarray(spacing_m, dtype=np.float64)
    dv = np.asarray(ahead_speed_mps, dtype=np.float64) - np.asarray(speed_mps, dtype=np.float64)
    return s + dv * step_s + 0.5 * np.asarray(ahead_accel_mps2, dtype=np.float64) * step_s**2


def collision_speed_mps(
    ahead_next_speed_mps: ArrayLike, next_spacing_m: ArrayLike, vehicle: Vehicle, road: Road
) -> FloatArray:
    """Eq 10, 3rd line: sqrt(v_{n-1}(t+dt)^2 + 2 b_desired (s(t+dt) - s_j)), 0 inside s_j."""
    vl = np.asarray(ahead_next_speed_mps, dtype=np.float64)
    room = np.asarray(next_spacing_m, dtype=np.float64) - road.jam_spacing_m
    return np.sqrt(np.maximum(vl * vl + 2.0 * vehicle.desired_decel_mps2 * room, 0.0))
