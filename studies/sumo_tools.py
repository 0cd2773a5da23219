"""Eclipse SUMO for the side-by-side runs: where the `eclipse-sumo` wheel put it, and our model's
parameters in SUMO's terms (the vTypes; why each is chosen: `studies.sumo_export`).

SUMO is optional (`requirements-sumo.txt`): `find_sumo` gives None without it, `require_sumo`
says how to install it.
"""

from __future__ import annotations

import importlib
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from platoon.behaviour.planner import MotionPlanner
from platoon.engine import LanePolicy, SimConfig
from platoon.model.dynamics import max_accel_mps2

#: SUMO 1.28's default emission class (`tests/test_sumo.py` asks SUMO for an unset vType's);
#: written explicitly into both vTypes so that it is known and the same for both classes.
DEFAULT_EMISSION_CLASS = "HBEFA4/PC_petrol_Euro-4"
#: Petrol density turning SUMO's fuel mass (mg) into litres: SUMO's own (its fuel_abs in mg over
#: the same run with --emissions.volumetric-fuel, in ml, is 742 for HBEFA4 petrol).
GASOLINE_DENSITY_MG_PER_L = 742_000.0
#: vClass of the CAVs when the platooning lanes are expressed as lane permissions.
CAV_VCLASS = "custom1"


@dataclass(frozen=True)
class SumoTools:
    """Where the eclipse-sumo wheel put SUMO."""

    home: Path
    sumo: Path
    netconvert: Path

    @property
    def tools(self) -> Path:
        """SUMO_HOME/tools: traci, sumolib, simpla."""
        return self.home / "tools"


def find_sumo() -> SumoTools | None:
    """SUMO from the `sumo` package (eclipse-sumo), or None when it is not installed."""
    try:
        sumo_pkg = importlib.import_module("sumo")
    except ImportError:
        return None
    home = Path(str(sumo_pkg.SUMO_HOME))
    tools = SumoTools(home, home / "bin" / "sumo", home / "bin" / "netconvert")
    if not (tools.sumo.is_file() and tools.netconvert.is_file() and tools.tools.is_dir()):
        return None
    return tools


def require_sumo() -> SumoTools:
    """SUMO, or RuntimeError saying how to install it."""
    tools = find_sumo()
    if tools is None:
        raise RuntimeError(
            "SUMO is not installed: ./dev exec pip install -r requirements-sumo.txt"
        )
    return tools


def import_sumo_tools(tools: SumoTools) -> tuple[Any, Any]:
    """traci and simpla from SUMO_HOME/tools (simpla reads SUMO_HOME at import)."""
    os.environ["SUMO_HOME"] = str(tools.home)
    if str(tools.tools) not in sys.path:
        sys.path.append(str(tools.tools))
    return importlib.import_module("traci"), importlib.import_module("simpla")


@dataclass(frozen=True)
class SumoTypes:
    """The vType parameters derived from the model (SI)."""

    length_m: float
    min_gap_m: float
    human_tau_s: float
    cav_tau_s: float
    accel_mps2: float
    decel_mps2: float
    emergency_decel_mps2: float
    free_speed_mps: float


def sumo_types(config: SimConfig, cav_tau_s: float | None = None) -> SumoTypes:
    """vType parameters for `config` (see `studies.sumo_export` for each choice)."""
    m = config.model
    road, veh = m.road, m.vehicle
    s_j = road.jam_spacing_m
    k_c = road.saturation_flow_vps / road.capacity_speed_mps  # veh/m at capacity
    human_tau = (1.0 / k_c - s_j) / road.capacity_speed_mps
    tau = m.controller.time_gap_s + s_j / road.free_speed_mps if cav_tau_s is None else cav_tau_s
    a_max = float(max_accel_mps2(np.array([road.capacity_speed_mps]), veh, road)[0])
    a_min = MotionPlanner(m).min_accel_mps2
    return SumoTypes(
        length_m=veh.length_m,
        min_gap_m=max(s_j - veh.length_m, 0.0),
        human_tau_s=human_tau,
        cav_tau_s=tau,
        accel_mps2=a_max,
        decel_mps2=veh.desired_decel_mps2,
        emergency_decel_mps2=-a_min,
        free_speed_mps=road.free_speed_mps,
    )


def platoons(config: SimConfig) -> bool:
    """Whether the run has CAVs that platoon (then SUMO runs with simpla)."""
    return config.cav_share > 0.0 and config.policy.lanes is not LanePolicy.NONE
