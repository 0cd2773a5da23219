"""Fuel (VT-CPFM-1, paper eqs 15-17 corrected), platoon drag reduction, and delay (eq 18).

Corrections from models.md section 1: no "+alpha3 v" term; P = F_e v / (1000 eta_d) is engine kW;
the C_r1 term takes v in km/h; the inertia term carries 1.04 m a; FC = alpha0 when P < 0.
The drag fit of models.md section 4 is this project's construction, not a published fit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from platoon.model.dynamics import FloatArray, grade_resistance_n, rolling_resistance_n
from platoon.model.params import AIR_DENSITY_KG_M3, Fuel, Road, Vehicle

#: Bumper gaps below a quarter of a car length are outside the fit's anchors (models.md s4).
_MIN_GAP_RATIO = 0.25


def engine_power_kw(
    speed_mps: ArrayLike,
    accel_mps2: ArrayLike,
    vehicle: Vehicle,
    road: Road,
    drag_ratio: ArrayLike = 1.0,
) -> FloatArray:
    """Eqs 16-17 corrected: P = F_e v / (1000 eta_d), F_e = R_g + R_r + 1.04 m a + R_a.

    `drag_ratio` scales C_d for a vehicle in a platoon (1 = alone).
    """
    v = np.asarray(speed_mps, dtype=np.float64)
    a = np.asarray(accel_mps2, dtype=np.float64)
    aero_n = (
        0.5
        * AIR_DENSITY_KG_M3
        * vehicle.drag_coefficient
        * np.asarray(drag_ratio)
        * road.altitude_factor
        * vehicle.frontal_area_m2
        * v
        * v
    )
    force_n = (
        grade_resistance_n(vehicle, road)
        + rolling_resistance_n(v, vehicle, road)
        + vehicle.rotating_mass_factor * vehicle.mass_kg * a
        + aero_n
    )
    return force_n * v / (1000.0 * vehicle.driveline_efficiency)


def fuel_rate_lps(power_kw: ArrayLike, fuel: Fuel) -> FloatArray:
    """VT-CPFM-1 (eq 15 corrected): alpha0 + alpha1 P + alpha2 P^2 for P >= 0, alpha0 otherwise."""
    p = np.maximum(np.asarray(power_kw, dtype=np.float64), 0.0)
    return fuel.alpha0_lps + fuel.alpha1_lps_per_kw * p + fuel.alpha2_lps_per_kw2 * p * p


def follower_drag_ratio(front_gap_m: ArrayLike, length_m: float) -> FloatArray:
    """Drag ratio of a car with a platoon member ahead: 1 - 0.2175 x^-0.727, x = gap / L."""
    x = np.maximum(np.asarray(front_gap_m, dtype=np.float64) / length_m, _MIN_GAP_RATIO)
    return 1.0 - 0.2175 * x**-0.727


def rear_drag_ratio(rear_gap_m: ArrayLike, length_m: float) -> FloatArray:
    """Drag ratio of a car with a platoon member behind: max(0.6, 1 - 0.03 x^-2.74)."""
    x = np.maximum(np.asarray(rear_gap_m, dtype=np.float64) / length_m, _MIN_GAP_RATIO)
    return np.maximum(0.6, 1.0 - 0.03 * x**-2.74)


def platoon_drag_ratio(
    front_gap_m: ArrayLike,
    has_front: ArrayLike,
    rear_gap_m: ArrayLike,
    has_rear: ArrayLike,
    length_m: float,
) -> FloatArray:
    """C_d,eff / C_d = r_f(d_f) r_r(d_r), each factor 1 where that platoon neighbour is absent."""
    front = np.where(
        has_front, follower_drag_ratio(np.where(has_front, front_gap_m, 1.0), length_m), 1.0
    )
    rear = np.where(has_rear, rear_drag_ratio(np.where(has_rear, rear_gap_m, 1.0), length_m), 1.0)
    return front * rear


def delay_increment_s(speed_mps: ArrayLike, free_speed_mps: float, step_s: float) -> FloatArray:
    """Eq 18, one step: (v_f - v) / v_f dt (negative above v_f, as a joiner may briefly be)."""
    return (free_speed_mps - np.asarray(speed_mps, dtype=np.float64)) / free_speed_mps * step_s
