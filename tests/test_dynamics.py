"""Eqs 1-6: bounds of the Camry-like car against values computed by hand (in the comments)."""

from __future__ import annotations

import printed_forms as printed
import pytest

from platoon.model.dynamics import (
    aero_resistance_n,
    max_accel_mps2,
    min_accel_mps2,
    rolling_resistance_n,
    tractive_force_n,
)
from platoon.model.params import Road, Vehicle, kmh

CAR, ROAD = Vehicle(), Road()


def test_tractive_force_friction_limited_at_low_speed() -> None:
    # m_ta g mu = 0.60 * 1495 kg * 9.8066 * 0.6 = 5277.9 N (engine force is unbounded at v = 0).
    assert tractive_force_n(0.0, CAR, ROAD) == pytest.approx(5277.9, abs=0.1)
    # At 100 km/h the engine limits: 3600 * 0.92 * 151 kW / 100 km/h = 5001.1 N.
    assert tractive_force_n(kmh(100), CAR, ROAD) == pytest.approx(5001.1, abs=0.1)


@pytest.mark.parametrize(
    ("speed_kmh", "expected_mps2"),
    [
        # (5277.9 - R_r 117.38) / 1495, R_r = 1495*9.8066*1.75*4.575/1000
        (0.0, 3.4519),
        # (5277.9 - R_a 73.48 - R_r 159.46) / 1495, R_r = 14660.9*1.75*(0.0328*50 + 4.575)/1000
        (50.0, 3.3746),
        # (5001.1 - R_a 293.92 - R_r 201.53) / 1495
        (100.0, 3.0138),
    ],
)
def test_max_accel_at_known_speeds(speed_kmh: float, expected_mps2: float) -> None:
    assert max_accel_mps2(kmh(speed_kmh), CAR, ROAD) == pytest.approx(expected_mps2, abs=5e-4)


def test_aero_resistance_at_100_kmh() -> None:
    # 0.5 * 1.2256 * 0.28 * 2.22 * 27.78^2 = 293.9 N (eq 2 in SI).
    assert aero_resistance_n(kmh(100), CAR, ROAD) == pytest.approx(293.9, abs=0.1)


def test_rolling_resistance_has_the_missing_thousandth() -> None:
    # Coefficient C_r0 (C_r1 v + C_r2)/1000 = 1.75 * 7.855 / 1000 = 0.0137 of the weight.
    weight_n = CAR.mass_kg * 9.8066
    corrected = rolling_resistance_n(kmh(100), CAR, ROAD)
    assert corrected / weight_n == pytest.approx(0.0137, abs=1e-4)
    # The printed eq 3 is 1000 times larger: more than ten times the car's weight.
    assert printed.rolling_resistance_n(kmh(100), CAR, ROAD) > 10 * weight_n


def test_min_accel_is_a_deceleration_of_about_5_mps2() -> None:
    assert min_accel_mps2(CAR, ROAD) == pytest.approx(-9.8066 * 0.6 * 0.85, rel=1e-9)
    assert min_accel_mps2(CAR, ROAD) < 0


@pytest.mark.parametrize("grade", [0.06, -0.06])
def test_min_accel_grade_adds_gravity(grade: float) -> None:
    """Uphill, gravity helps the brakes by g sin(theta); the printed (G + 1) factor is wrong."""
    road = Road(grade=grade)
    import math

    theta = math.atan(grade)
    expected = -9.8066 * (0.6 * 0.85 * math.cos(theta) + math.sin(theta))
    assert min_accel_mps2(CAR, road) == pytest.approx(expected, rel=1e-9)
    assert printed.min_accel_mps2(CAR, road) != pytest.approx(expected, abs=0.1)
