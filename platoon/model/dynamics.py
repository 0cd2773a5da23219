"""Vehicle dynamics bounds: tractive force, resistances, a_max and a_min (paper eqs 1-6), and the
throttle-level acceleration a(gamma) that vehicles speed up with (models.md s1).

Corrected as in models.md section 1: eq 1 with P in kW and v in km/h (= eta_d P[W] / v[m/s]),
eq 3 with the missing /1000, eq 6 with the grade adding to (not scaling) the braking force.
All functions take speeds as numpy arrays (or floats) in m/s and are elementwise.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from platoon.model.params import AIR_DENSITY_KG_M3, GRAVITY_MPS2, KMH_PER_MPS, Road, Vehicle

FloatArray = NDArray[np.float64]


def tractive_force_n(speed_mps: ArrayLike, vehicle: Vehicle, road: Road) -> FloatArray:
    """Eq 1: F = min(3600 eta_d P / v_kmh, m_ta g mu); the friction cap holds at v = 0."""
    v_kmh = np.asarray(speed_mps, dtype=np.float64) * KMH_PER_MPS
    friction_n = (
        vehicle.tractive_axle_share * vehicle.mass_kg * GRAVITY_MPS2 * road.friction_coefficient
    )
    with np.errstate(divide="ignore", over="ignore"):  # v -> 0: engine force -> inf
        engine_n = 3600.0 * vehicle.driveline_efficiency * vehicle.power_kw / v_kmh
    return np.minimum(engine_n, friction_n)


def aero_resistance_n(speed_mps: ArrayLike, vehicle: Vehicle, road: Road) -> FloatArray:
    """Eq 2: R_a = rho C_d C_h A_f v^2 / 2 (SI)."""
    v = np.asarray(speed_mps, dtype=np.float64)
    area_m2 = vehicle.drag_coefficient * road.altitude_factor * vehicle.frontal_area_m2
    return 0.5 * AIR_DENSITY_KG_M3 * area_m2 * v * v


def rolling_resistance_n(speed_mps: ArrayLike, vehicle: Vehicle, road: Road) -> FloatArray:
    """Eq 3 corrected: R_r = m g cos(theta) C_r0 (C_r1 v_kmh + C_r2) / 1000 (models.md s1)."""
    v_kmh = np.asarray(speed_mps, dtype=np.float64) * KMH_PER_MPS
    cos_theta = 1.0 / math.sqrt(1.0 + road.grade**2)
    return (
        vehicle.mass_kg
        * GRAVITY_MPS2
        * cos_theta
        * road.rolling_c0
        * (vehicle.rolling_c1_h_per_km * v_kmh + vehicle.rolling_c2)
        / 1000.0
    )


def grade_resistance_n(vehicle: Vehicle, road: Road) -> float:
    """Eq 4: R_g = m g G (small-angle)."""
    return vehicle.mass_kg * GRAVITY_MPS2 * road.grade


def kernel_constants(vehicle: Vehicle, road: Road) -> list[float]:
    """Eqs 1-5's constants in the order the compiled kernels read them (the planner's and the
    formation's), each as the functions above compute it (Python floats, left to right, so a
    kernel's arithmetic gives their bits): rho C_d C_h A_f / 2, m g cos(theta) C_r0, C_r1, C_r2,
    R_g, 3600 eta_d P, m_ta g mu, the throttle level gamma, m."""
    area_m2 = vehicle.drag_coefficient * road.altitude_factor * vehicle.frontal_area_m2
    cos_theta = 1.0 / math.sqrt(1.0 + road.grade**2)
    return [
        0.5 * AIR_DENSITY_KG_M3 * area_m2,
        vehicle.mass_kg * GRAVITY_MPS2 * cos_theta * road.rolling_c0,
        vehicle.rolling_c1_h_per_km,
        vehicle.rolling_c2,
        grade_resistance_n(vehicle, road),
        3600.0 * vehicle.driveline_efficiency * vehicle.power_kw,
        vehicle.tractive_axle_share * vehicle.mass_kg * GRAVITY_MPS2 * road.friction_coefficient,
        vehicle.throttle,
        vehicle.mass_kg,
    ]


def resistance_n(speed_mps: ArrayLike, vehicle: Vehicle, road: Road) -> FloatArray:
    """R_a + R_r + R_g, the force the engine must overcome at constant speed."""
    return (
        aero_resistance_n(speed_mps, vehicle, road)
        + rolling_resistance_n(speed_mps, vehicle, road)
        + grade_resistance_n(vehicle, road)
    )


def max_accel_mps2(speed_mps: ArrayLike, vehicle: Vehicle, road: Road) -> FloatArray:
    """Eq 5: a_max = (F - R_a - R_r - R_g) / m."""
    return (
        tractive_force_n(speed_mps, vehicle, road) - resistance_n(speed_mps, vehicle, road)
    ) / vehicle.mass_kg


def throttle_accel_mps2(
    speed_mps: ArrayLike, vehicle: Vehicle, road: Road, resist_n: ArrayLike | None = None
) -> FloatArray:
    """The enhanced RPA's a(gamma) = (gamma F - R) / m at the vehicle's throttle level gamma
    (models.md s1; `Vehicle.throttle`): the acceleration it speeds up with; eq 5 at gamma = 1."""
    r = resistance_n(speed_mps, vehicle, road) if resist_n is None else np.asarray(resist_n)
    force_n = vehicle.throttle * tractive_force_n(speed_mps, vehicle, road)
    return np.asarray((force_n - r) / vehicle.mass_kg)


def coast_accel_mps2(
    speed_mps: ArrayLike, vehicle: Vehicle, road: Road, resist_n: ArrayLike | None = None
) -> FloatArray:
    """Zero-throttle acceleration -R/m, the enhanced RPA's gentlest braking (models.md s1)."""
    r = resistance_n(speed_mps, vehicle, road) if resist_n is None else np.asarray(resist_n)
    return np.asarray(-r / vehicle.mass_kg, dtype=np.float64)


def min_accel_mps2(vehicle: Vehicle, road: Road) -> float:
    """Eq 6 corrected: a_min = -g (mu b_e cos(theta) + sin(theta)) (models.md s1), negative."""
    theta = np.arctan(road.grade)
    return float(
        -GRAVITY_MPS2
        * (road.friction_coefficient * vehicle.braking_efficiency * np.cos(theta) + np.sin(theta))
    )
