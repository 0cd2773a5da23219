"""Model parameters with units and sources (models.md section 2), as frozen dataclasses.

SI inside (m, s, kg; kW for engine power as in the paper's eq 1); km/h only in scenario files.
Every default names its source: "[source]", "[assumed]" or "[derived]" as in models.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from platoon.model.actuation import Actuation

KMH_PER_MPS = 3.6
GRAVITY_MPS2 = 9.8066  #: VT-CPFM code [source]
AIR_DENSITY_KG_M3 = 1.2256  #: sea level, Rakha et al. 2001 [source]


def kmh(speed_kmh: float) -> float:
    """Convert km/h to m/s."""
    return speed_kmh / KMH_PER_MPS


@dataclass(frozen=True)
class Vehicle:
    """A 2018 Toyota Camry LE 2.5, the paper's single vehicle type (models.md section 2)."""

    mass_kg: float = 1495.0  #: curb mass [assumed]
    power_kw: float = 151.0  #: engine power, 203 hp [source]
    driveline_efficiency: float = 0.92  #: eta_d, VT-CPFM Accord [source]; used in eq 1 and fuel
    tractive_axle_share: float = 0.60  #: p_ta, mass share on the driven (front) axle [source]
    braking_efficiency: float = 0.85  #: b_e in eq 6 [assumed]: gives a_min = -5.0 m/s2
    drag_coefficient: float = 0.28  #: C_d [assumed]
    frontal_area_m2: float = 2.22  #: A_f [assumed]
    rolling_c1_h_per_km: float = 0.0328  #: C_r1, radial tyres [source]
    rolling_c2: float = 4.575  #: C_r2, radial tyres [source]
    rotating_mass_factor: float = 1.04  #: VT-CPFM inertia factor [source]; fuel only
    length_m: float = 4.88  #: 192 in [source]
    desired_decel_mps2: float = 3.4  #: b_desired in eqs 7 and 10: AASHTO comfortable [assumed]
    #: gamma, the throttle level of the enhanced RPA's a(gamma) = (gamma F - R) / m, the
    #: acceleration drivers (and controllers) actually use (models.md s1): typical drivers use
    #: 0.60 of the maximum, the mean over the driving population of Snare (2002, VT thesis) and
    #: Rakha, Snare & Dion (TRR 1883, 2004) [source; applied to F as the Fadhloun-Rakha pedal
    #: input is: assumed]. 1.0 gives eq 5's a_max, the paper's printed bound.
    throttle: float = 0.6
    #: tau, the drivetrain's first-order lag between command and acceleration, s: 0 is the
    #: paper's ideal vehicle; Ploeg et al. (2011, 2014) identify about 0.1 s for a Prius-class
    #: car, Plexe's MSCFModel_CC defaults to 0.5 s [source, v2x.md]
    actuator_lag_s: float = 0.0
    #: d, the pure delay between command and actuator, s (Ploeg et al.: about 0.1-0.2 s of
    #: loop and actuation delay) [source, v2x.md]
    actuator_delay_s: float = 0.0

    @property
    def actuation(self) -> Actuation:
        """The drivetrain model of `platoon.model.actuation`."""
        return Actuation(self.actuator_lag_s, self.actuator_delay_s)


@dataclass(frozen=True)
class Road:
    """One lane of the paper's freeway links: Van Aerde parameters and surface (paper p. 6)."""

    free_speed_mps: float = kmh(100.0)  #: v_f
    capacity_speed_mps: float = kmh(85.0)  #: v_c, ~0.85 v_f
    saturation_flow_vps: float = 2480.0 / 3600.0  #: q_c per lane, veh/s
    jam_density_vpm: float = 0.180  #: k_j per lane, veh/m (180 veh/km)
    grade: float = 0.0  #: G, rise over run (positive uphill)
    friction_coefficient: float = 0.6  #: mu, road adhesion [source]
    rolling_c0: float = 1.75  #: C_r0, fair asphalt [source]
    altitude_factor: float = 1.0  #: C_h = 1 - 0.085 H[km]; sea level

    @property
    def jam_spacing_m(self) -> float:
        """s_j = 1/k_j, the front-to-front spacing of stopped vehicles."""
        return 1.0 / self.jam_density_vpm


@dataclass(frozen=True)
class Controller:
    """The constant-time-gap platooning controller, eqs 11-14 (sign corrected, models.md s1)."""

    time_gap_s: float = 0.6  #: h_des (paper)
    gain_per_s: float = 0.5  #: lambda > 0: spacing error decays as exp(-lambda t) [assumed]
    #: the law, by its name in `platoon.behaviour.controller.CONTROLLERS` (the paper's eq 13)
    law: str = "time_gap"


class FollowerSteadyState(StrEnum):
    """How the RPA steady-state term (eq 10, 2nd line) binds platoon followers (models.md s6).

    The paper enforces eq 10 on every vehicle, but with the road's q_c it caps a 0.6 s platoon at
    about 50 km/h. ``OFF`` ("controller", the default): followers keep eq 10's acceleration and
    collision terms and eqs 7-9, and their steady state is the controller's own (spacing
    s_j + h v). ``PLATOON_QC``: the
    steady-state term with q_c = 1 / (h_des + s_j / v_f), the platoon's saturation flow
    (equilibrium about 94 km/h at 0.6 s). ``ROAD_QC``: the printed reading, the road's q_c.
    """

    OFF = "controller"
    PLATOON_QC = "platoon_qc"
    ROAD_QC = "road_qc"


@dataclass(frozen=True)
class Platooning:
    """Dynamic formation rules (paper p. 9) and the RPA reading for followers (models.md s6)."""

    max_size: int = 22  #: vehicles per platoon, leader included (paper configs B, D, E)
    catchup_speed_factor: float = 1.07  #: a joiner may drive 7 % above the speed limit (paper)
    catchup_max_s: float = 6.5  #: ... for at most this long, else it leads a new platoon (paper)
    join_range_m: float = 150.0  #: a CAV joins a platoon whose tail is this close ahead [assumed]
    join_tolerance_m: float = 1.0  #: joined once the spacing error is within this [assumed]
    #: join only where the catch-up can close within `catchup_max_s` (`formation.join_reach_m`)
    #: [option, not in the paper, whose rule is this default `False`: every CAV in range tries]
    join_reach_check: bool = False
    #: after a join times out, the new leader waits this long before it tries again [option; the
    #: paper's "else it leads" is this default inf: it leads from then on]
    join_retry_s: float = math.inf
    follower_steady_state: FollowerSteadyState = FollowerSteadyState.OFF


@dataclass(frozen=True)
class Fuel:
    """VT-CPFM-1 fuel-rate coefficients, set A of models.md section 3 (Camry, label 29/41 mpg)."""

    alpha0_lps: float = 3.884e-4  #: idle rate, L/s
    alpha1_lps_per_kw: float = 7.270e-5  #: L/(s kW)
    alpha2_lps_per_kw2: float = 1.0e-6  #: L/(s kW^2), the convexity floor
    drag_reduction: bool = False  #: apply the platoon drag fit of models.md section 4


@dataclass(frozen=True)
class Model:
    """Everything the per-step physics needs, in one value that is cheap to pass around."""

    vehicle: Vehicle = field(default_factory=Vehicle)
    road: Road = field(default_factory=Road)
    controller: Controller = field(default_factory=Controller)
    platooning: Platooning = field(default_factory=Platooning)
    fuel: Fuel = field(default_factory=Fuel)
    step_s: float = 0.1  #: fixed integration step, s
