"""Eqs 7, 8 and 10: Van Aerde steady state and collision avoidance against analytic results."""

from __future__ import annotations

import math

import numpy as np
import printed_forms as printed
import pytest

from platoon.model.carfollowing import VanAerde, collision_accel_mps2, kinematic_decel_mps2
from platoon.model.params import Road, Vehicle, kmh

ROAD = Road()
VA = VanAerde.from_road(ROAD)


def test_constants_match_models_md() -> None:
    assert (VA.c1_m, VA.c2_m2ps, VA.c3_s) == pytest.approx((5.383, 4.806, 1.175), abs=1e-3)


def test_speed_at_jam_spacing_is_zero() -> None:
    assert VA.speed_mps(ROAD.jam_spacing_m) == pytest.approx(0.0, abs=1e-9)
    assert VA.speed_mps(3.0) == 0.0  # inside jam spacing: standing


def test_speed_at_capacity_spacing_is_capacity_speed() -> None:
    # Capacity: q_c = k_c v_c, so the spacing at capacity is v_c / q_c = 34.27 m.
    capacity_spacing_m = ROAD.capacity_speed_mps / ROAD.saturation_flow_vps
    assert capacity_spacing_m == pytest.approx(34.27, abs=0.01)
    assert VA.speed_mps(capacity_spacing_m) == pytest.approx(ROAD.capacity_speed_mps, rel=1e-9)


def test_speed_inverts_spacing() -> None:
    spacings = np.linspace(ROAD.jam_spacing_m, 2000.0, 400)
    assert VA.spacing_m(VA.speed_mps(spacings)) == pytest.approx(spacings, rel=1e-9)
    speeds = np.linspace(0.0, 0.999 * ROAD.free_speed_mps, 400)
    assert VA.speed_mps(VA.spacing_m(speeds)) == pytest.approx(speeds, abs=1e-7)


def test_speed_tends_to_free_speed() -> None:
    assert VA.speed_mps(1e7) == pytest.approx(ROAD.free_speed_mps, rel=1e-6)


def test_printed_form_fails_the_same_checks() -> None:
    capacity_spacing_m = ROAD.capacity_speed_mps / ROAD.saturation_flow_vps
    at_capacity = printed.van_aerde_speed_mps(capacity_spacing_m, ROAD, ROAD.capacity_speed_mps)
    assert math.isnan(at_capacity) or abs(at_capacity - ROAD.capacity_speed_mps) > 1.0
    at_jam = printed.van_aerde_speed_mps(ROAD.jam_spacing_m, ROAD, 0.0)
    assert math.isnan(at_jam) or abs(at_jam) > 1.0


def test_kinematic_decel_matches_eq_8_and_stops_at_jam_spacing() -> None:
    v, vl, s = 25.0, 15.0, 45.0
    printed_eq8 = (v**2 - vl**2 + math.sqrt((v**2 - vl**2) ** 2)) / (4 * (s - ROAD.jam_spacing_m))
    assert kinematic_decel_mps2(v, vl, s, ROAD.jam_spacing_m) == pytest.approx(printed_eq8)
    # Decelerating at b_kin the follower reaches v_l after (v^2 - v_l^2) / (2 b) = s - s_j.
    b = kinematic_decel_mps2(v, vl, s, ROAD.jam_spacing_m)
    assert (v**2 - vl**2) / (2 * b) == pytest.approx(s - ROAD.jam_spacing_m)
    assert kinematic_decel_mps2(15.0, 25.0, s, ROAD.jam_spacing_m) == 0.0  # opening: none
    assert kinematic_decel_mps2(5.0, 0.0, ROAD.jam_spacing_m, ROAD.jam_spacing_m) == math.inf


def test_collision_accel_brakes() -> None:
    car = Vehicle()
    b = 2.0
    assert collision_accel_mps2(b, car, ROAD) == pytest.approx(-(b**2) / car.desired_decel_mps2)
    assert printed.collision_accel_mps2(b, car, ROAD) > 0  # printed eq 7 would speed up


def test_section_6_equilibria() -> None:
    """models.md s6: at h_des = 0.6 s and 100 km/h (spacing 22.22 m) the steady-state term allows
    50.5 km/h with the road's q_c and 94.4 km/h with the platoon's saturation flow."""
    spacing = ROAD.jam_spacing_m + 0.6 * kmh(100)
    assert spacing == pytest.approx(22.22, abs=0.01)
    assert VA.speed_mps(spacing) * 3.6 == pytest.approx(50.5, abs=0.1)
    platoon_qc = 1.0 / (0.6 + ROAD.jam_spacing_m / ROAD.free_speed_mps)
    assert platoon_qc * 3600 == pytest.approx(4500.0)
    assert VanAerde.from_road(ROAD, platoon_qc).speed_mps(spacing) * 3.6 == pytest.approx(
        94.4, abs=0.1
    )


def test_invalid_van_aerde_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="c3"):
        VanAerde.from_road(ROAD, saturation_flow_vps=4.0)
