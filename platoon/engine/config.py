"""A run's configuration: one type for every road (a single lane is a corridor of one lane).

`SimConfig` is what a scenario file becomes (`platoon.scenario.load`) and what the engine, the
world, the coordinator and the CAV nodes are built from. `single_lane` builds the one-lane,
no-ramp case from the single-lane scenario's terms (a road length and one flow).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import StrEnum
from types import MappingProxyType

from platoon.behaviour.degradation import Degradation
from platoon.behaviour.lanechange.base import LaneChange
from platoon.behaviour.misbehaviour import Plausibility
from platoon.behaviour.stability import stabilised
from platoon.comms.channel import Channel
from platoon.comms.freshness import Freshness
from platoon.comms.radar import Radar
from platoon.model.params import Model
from platoon.road.corridor import END, START, Corridor, OdFlow
from platoon.types import VehicleClass, VehicleParams

#: "Unlimited" platoon size, as an int that the formation rules can compare with.
UNLIMITED = 10**9


class LanePolicy(StrEnum):
    """Where CAVs platoon (paper Table 2)."""

    NONE = "none"  #: no platooning (the paper's baseline); CAVs drive as humans
    ALL = "all"  #: every main lane (configurations A, B)
    LEFTMOST_1 = "leftmost_1"  #: the leftmost lane (C, D)
    LEFTMOST_2 = "leftmost_2"  #: the two leftmost lanes (E)


@dataclass(frozen=True)
class PlatoonPolicy:
    """A platooning configuration of the paper (Table 2 and p. 10)."""

    lanes: LanePolicy = LanePolicy.LEFTMOST_2
    max_size: int | None = 22  #: vehicles per platoon (None: unlimited); overrides Model's
    per_link: bool = True  #: platoons break at link ends (B, D, E) or connect across links

    def platooning_lanes(self, lanes: int) -> tuple[int, ...]:
        """The main lanes (0 = rightmost) on which platoons may form."""
        if self.lanes is LanePolicy.NONE:
            return ()
        if self.lanes is LanePolicy.ALL:
            return tuple(range(lanes))
        k = 1 if self.lanes is LanePolicy.LEFTMOST_1 else 2
        return tuple(range(max(lanes - k, 0), lanes))


#: The paper's configurations A-E (Table 2) and its no-platooning baseline.
PAPER_CONFIGURATIONS: Mapping[str, PlatoonPolicy] = MappingProxyType(
    {
        "none": PlatoonPolicy(LanePolicy.NONE, None, False),
        "A": PlatoonPolicy(LanePolicy.ALL, None, False),
        "B": PlatoonPolicy(LanePolicy.ALL, 22, True),
        "C": PlatoonPolicy(LanePolicy.LEFTMOST_1, None, False),
        "D": PlatoonPolicy(LanePolicy.LEFTMOST_1, 22, True),
        "E": PlatoonPolicy(LanePolicy.LEFTMOST_2, 22, True),
    }
)


@dataclass(frozen=True)
class Incident:
    """A slowdown: at `start_s` the vehicle nearest downstream of `position_m` in `lane` (the
    last one at or past it) must brake to `speed_mps`, as hard as it takes, and hold it for
    `duration_s`."""

    start_s: float
    duration_s: float
    speed_mps: float
    position_m: float = 0.0
    lane: int = 0


@dataclass(frozen=True)
class Overrides:
    """Parameters that may differ between vehicles of one run (None: the run's value).

    Set per class or per vehicle in a scenario's `fleet` section, or announced by a CAV node
    (`platoon cav --ros-args -p time_gap_s:=0.8`); every part of the run (engine, world
    referee, coordinator, measures, plots) takes a vehicle's parameters from `Fleet.model_of`.
    """

    mass_kg: float | None = None
    power_kw: float | None = None
    time_gap_s: float | None = None
    gain_per_s: float | None = None
    actuator_lag_s: float | None = None  #: the drivetrain (`platoon.model.actuation`)
    actuator_delay_s: float | None = None

    def apply(self, model: Model) -> Model:
        """`model` with these values in place of its own."""
        vehicle, controller = model.vehicle, model.controller
        if self.mass_kg is not None:
            vehicle = replace(vehicle, mass_kg=self.mass_kg)
        if self.power_kw is not None:
            vehicle = replace(vehicle, power_kw=self.power_kw)
        if self.actuator_lag_s is not None:
            vehicle = replace(vehicle, actuator_lag_s=self.actuator_lag_s)
        if self.actuator_delay_s is not None:
            vehicle = replace(vehicle, actuator_delay_s=self.actuator_delay_s)
        if self.time_gap_s is not None:
            controller = replace(controller, time_gap_s=self.time_gap_s)
        if self.gain_per_s is not None:
            controller = replace(controller, gain_per_s=self.gain_per_s)
        return replace(model, vehicle=vehicle, controller=controller)

    def merged(self, other: Overrides) -> Overrides:
        """These overrides with `other`'s set values on top."""
        return Overrides(
            *(
                b if b is not None else a
                for a, b in zip(self.values(), other.values(), strict=True)
            )
        )

    def values(self) -> tuple[float | None, ...]:
        """The fields in declaration order."""
        return (
            self.mass_kg,
            self.power_kw,
            self.time_gap_s,
            self.gain_per_s,
            self.actuator_lag_s,
            self.actuator_delay_s,
        )


def announced(model: Model, params: VehicleParams) -> Overrides:
    """The overrides a CAV node's announced parameters make to `model` (its scenario's): only
    the values that differ, so a node that changes nothing changes nothing."""

    def differs(value: float, own: float) -> float | None:
        return None if value == own else value

    return Overrides(
        mass_kg=differs(params.mass_kg, model.vehicle.mass_kg),
        power_kw=differs(params.power_kw, model.vehicle.power_kw),
        time_gap_s=differs(params.time_gap_s, model.controller.time_gap_s),
        gain_per_s=differs(params.gain_per_s, model.controller.gain_per_s),
    )


@dataclass(frozen=True)
class Fleet:
    """Heterogeneous fleets: overrides per vehicle class, then per vehicle id."""

    by_class: Mapping[VehicleClass, Overrides] = field(default_factory=dict)
    by_vehicle: Mapping[int, Overrides] = field(default_factory=dict)

    def overrides_of(self, vehicle_id: int, vehicle_class: int) -> Overrides:
        """The overrides that apply to one vehicle (its class's, then its own)."""
        out = self.by_class.get(VehicleClass(vehicle_class), Overrides())
        own = self.by_vehicle.get(vehicle_id)
        return out if own is None else out.merged(own)

    def model_of(
        self, base: Model, vehicle_id: int, vehicle_class: int
    ) -> tuple[Model, str | None]:
        """The model one vehicle drives with (the one place that says so): `base` with its
        class's and its own overrides, its time gap raised to the string-stable bound of its
        drivetrain if below it (`behaviour.stability`), and why it was raised (None: not)."""
        return stabilised(self.overrides_of(vehicle_id, vehicle_class).apply(base))

    def with_vehicle(self, vehicle_id: int, overrides: Overrides) -> Fleet:
        """This fleet with one vehicle's overrides added (on top of any it had)."""
        own = self.by_vehicle.get(vehicle_id, Overrides()).merged(overrides)
        return replace(self, by_vehicle={**self.by_vehicle, vehicle_id: own})


@dataclass(frozen=True)
class V2x:
    """The radio, the radar, the degradation ladder and the misbehaviour checks of every CAV
    (defaults: perfect; the checks on)."""

    channel: Channel = field(default_factory=Channel)
    radar: Radar = field(default_factory=Radar)
    degradation: Degradation = field(default_factory=Degradation)
    plausibility: Plausibility = field(default_factory=Plausibility)
    security: Freshness = field(default_factory=Freshness)  #: signed messages' window


@dataclass(frozen=True)
class SimConfig:
    """A complete run on any road."""

    model: Model = field(default_factory=Model)
    corridor: Corridor = field(default_factory=Corridor)
    od: tuple[OdFlow, ...] = (OdFlow(START, END, 3600.0),)
    cav_share: float = 0.5  #: market penetration, 0..1
    poisson: bool = True  #: exponential headways per OD pair (else uniform)
    demand_until_s: float = float("inf")  #: no arrivals after this
    duration_s: float = 600.0
    seed: int = 1
    policy: PlatoonPolicy = field(default_factory=PlatoonPolicy)
    lane_change: LaneChange = field(default_factory=LaneChange)
    incidents: tuple[Incident, ...] = ()
    fleet: Fleet = field(default_factory=Fleet)
    v2x: V2x = field(default_factory=V2x)
    record_trajectories: bool = False
    #: book `fuel_drag_on_l` (the fuel with the drag fit whatever `fuel.drag_reduction` says), so
    #: that one run gives both of a study's drag switches; off, trips carry NaN there
    book_both_fuels: bool = False

    def model_of(self, vehicle_id: int, vehicle_class: int) -> Model:
        """The model one vehicle drives with: the run's, with its class's and its own overrides,
        its time gap raised to the string-stable bound of its drivetrain if below it."""
        return self.fleet.model_of(self.model, vehicle_id, vehicle_class)[0]

    @property
    def steps(self) -> int:
        """Steps in `duration_s`."""
        return round(self.duration_s / self.model.step_s)


@dataclass(frozen=True)
class Demand:
    """Arrivals at a single-lane road's start (the terms of `single_lane`)."""

    flow_vph: float = 1800.0  #: mean arrival rate, veh/h
    cav_share: float = 0.5  #: market penetration rate of CAVs, 0..1
    poisson: bool = True  #: exponential headways (else uniform)
    until_s: float = float("inf")  #: no arrivals after this time


def single_lane(
    *,
    model: Model | None = None,
    road_length_m: float = 3000.0,
    duration_s: float = 600.0,
    demand: Demand | None = None,
    incidents: tuple[Incident, ...] = (),
    seed: int = 1,
    fleet: Fleet | None = None,
    record_trajectories: bool = False,
    v2x: V2x | None = None,
) -> SimConfig:
    """One lane of `road_length_m`, no ramps, one flow from start to end; platoons form on the
    lane (up to the model's `max_size`) and are not cut at link ends."""
    model = model or Model()
    demand = demand or Demand()
    return SimConfig(
        model=model,
        corridor=Corridor(link_lengths_m=(road_length_m,), lanes=1),
        od=(OdFlow(START, END, demand.flow_vph),),
        cav_share=demand.cav_share,
        poisson=demand.poisson,
        demand_until_s=demand.until_s,
        duration_s=duration_s,
        seed=seed,
        policy=PlatoonPolicy(LanePolicy.ALL, model.platooning.max_size, per_link=False),
        incidents=incidents,
        fleet=fleet or Fleet(),
        v2x=v2x or V2x(),
        record_trajectories=record_trajectories,
    )
