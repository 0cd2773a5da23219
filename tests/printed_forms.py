"""The paper's equations exactly as printed, kept only so tests can show each correction matters.

Every function here is wrong on purpose (models.md section 1); nothing outside tests imports them.
"""

from __future__ import annotations

import math

from platoon.model.params import GRAVITY_MPS2, KMH_PER_MPS, Road, Vehicle


def rolling_resistance_n(speed_mps: float, vehicle: Vehicle, road: Road) -> float:
    """Eq 3 as printed: m g C_r0 (C_r1 v + C_r2), without the /1000."""
    return (
        vehicle.mass_kg
        * GRAVITY_MPS2
        * road.rolling_c0
        * (vehicle.rolling_c1_h_per_km * speed_mps * KMH_PER_MPS + vehicle.rolling_c2)
    )


def min_accel_mps2(vehicle: Vehicle, road: Road) -> float:
    """Eq 6 as printed: -(G + 1) g mu b_e."""
    return (
        -(road.grade + 1.0) * GRAVITY_MPS2 * road.friction_coefficient * vehicle.braking_efficiency
    )


def collision_accel_mps2(b_kin: float, vehicle: Vehicle, road: Road) -> float:
    """Eq 7 as printed: +b_kin^2 / (b_desired + g G), a positive number."""
    return b_kin**2 / (vehicle.desired_decel_mps2 + GRAVITY_MPS2 * road.grade)


def van_aerde_speed_mps(spacing_m: float, road: Road, speed_mps: float = 0.0) -> float:
    """Eq 10, 2nd line as printed: c2 with (v - v_f)^2 and A with (c1 + c3 v_f - s)^2.

    Returns nan where the printed discriminant is negative (a complex speed).
    """
    vf, vc, kj, qc = (
        road.free_speed_mps,
        road.capacity_speed_mps,
        road.jam_density_vpm,
        road.saturation_flow_vps,
    )
    c1 = vf / (kj * vc**2) * (2 * vc - vf)
    c2 = vf / (kj * vc**2) * (speed_mps - vf) ** 2
    c3 = 1 / qc - vf / (kj * vc**2)
    s = spacing_m
    a = (c1 + c3 * vf - s) ** 2 - 4 * c3 * (s * vf - c1 * vf - c2)
    if a < 0:
        return math.nan
    return (-c1 + c3 * vf + s - math.sqrt(a)) / (2 * c3)


def time_gap_accel_mps2(
    spacing_m: float,
    speed_mps: float,
    ahead_speed_mps: float,
    time_gap_s: float,
    gain_per_s: float,
    jam_spacing_m: float,
) -> float:
    """Eq 13 as printed: (-lambda e + v_{n-1} - v_n) / h."""
    e = spacing_m - jam_spacing_m - time_gap_s * speed_mps
    return (-gain_per_s * e + ahead_speed_mps - speed_mps) / time_gap_s


def engine_power_printed(speed_mps: float, vehicle: Vehicle, road: Road) -> float:
    """Eqs 16-17 as printed at steady speed: P = F_e v (in W, called kW), cruise only."""
    v = speed_mps
    m, g = vehicle.mass_kg, GRAVITY_MPS2
    f = (
        m * g * road.grade
        + m * g * road.rolling_c0 * vehicle.rolling_c2 / 1000
        + m * g * road.rolling_c0 * vehicle.rolling_c1_h_per_km / 1000 * v
        + 0.5 * 1.2256 * vehicle.drag_coefficient * vehicle.frontal_area_m2 * v * v
    )
    return f * v
