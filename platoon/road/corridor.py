"""A straight multi-lane freeway corridor: links, main lanes, on- and off-ramps, OD demand.

Geometry (one longitudinal coordinate, the front bumper's distance from the corridor start, m):
- links of given lengths one after the other (the paper's average link is 500 m, p. 10);
- `lanes` main lanes, lane 0 the rightmost, lane `lanes - 1` the leftmost (the paper platoons on
  the two leftmost lanes);
- an on-ramp is an acceleration lane to the right of lane 0 from the start of its link over
  `length_m`; entering vehicles must merge into lane 0 before it ends (it ends in a wall);
- an off-ramp is a diverge at the end of its link; exiting vehicles leave from lane 0 there.

Ramp lanes carry negative lane numbers: on-ramp r is lane -(r + 1). Vehicles come from an origin
(`START` or an on-ramp) and go to a destination (an off-ramp or `END`); demand is an OD table in
veh/h per pair, drawn by a seeded RNG (Poisson or uniform headways per pair), each vehicle a CAV
with probability = the market penetration (`platoon.road.demand`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def _frozen(array: FloatArray) -> FloatArray:
    """`array`, read-only: a cached geometry array is shared by every caller."""
    array.flags.writeable = False
    return array


START = "start"  #: origin name of the corridor's upstream end
END = "end"  #: destination name of the corridor's downstream end


@dataclass(frozen=True)
class OnRamp:
    """An acceleration lane to the right of lane 0 from the start of link `link`."""

    name: str
    link: int  #: index of the link it joins (0 = first)
    length_m: float = 250.0  #: acceleration lane length; it ends, entering vehicles must merge
    entry_speed_mps: float = 60.0 / 3.6  #: speed at which vehicles come off the ramp [assumed]


@dataclass(frozen=True)
class OffRamp:
    """A diverge at the end of link `link`: exiting vehicles leave there from lane 0."""

    name: str
    link: int


@dataclass(frozen=True)
class OdFlow:
    """Demand of one origin-destination pair."""

    origin: str  #: START or an on-ramp name
    destination: str  #: an off-ramp name or END
    flow_vph: float


@dataclass(frozen=True)
class Corridor:
    """The corridor's geometry; validated on construction (ValueError naming the problem)."""

    link_lengths_m: tuple[float, ...] = (500.0,) * 6
    lanes: int = 3
    on_ramps: tuple[OnRamp, ...] = ()
    off_ramps: tuple[OffRamp, ...] = ()

    def __post_init__(self) -> None:
        if not self.link_lengths_m or min(self.link_lengths_m) <= 0.0:
            raise ValueError("links: need at least one link, each of positive length")
        if not 1 <= self.lanes <= 6:
            raise ValueError(f"lanes: must be 1..6, got {self.lanes}")
        names = [r.name for r in self.on_ramps] + [o.name for o in self.off_ramps]
        if len(set(names)) != len(names) or START in names or END in names:
            raise ValueError(f"ramp names must be unique and not {START!r}/{END!r}")
        n = len(self.link_lengths_m)
        links_with_on = [r.link for r in self.on_ramps]
        if len(set(links_with_on)) != len(links_with_on):
            raise ValueError("on_ramps: at most one per link")
        for r in self.on_ramps:
            if not 0 <= r.link < n:
                raise ValueError(f"on-ramp {r.name}: link {r.link} out of range 0..{n - 1}")
            if not 50.0 <= r.length_m <= self.link_lengths_m[r.link]:
                raise ValueError(f"on-ramp {r.name}: length must be 50 m .. its link's length")
            if r.entry_speed_mps <= 0.0:
                raise ValueError(f"on-ramp {r.name}: entry speed must be > 0")
        for o in self.off_ramps:
            if not 0 <= o.link < n - 1:
                raise ValueError(f"off-ramp {o.name}: link {o.link} out of range 0..{n - 2}")
        if len({r.link for r in self.off_ramps}) != len(self.off_ramps):
            raise ValueError("off_ramps: at most one per link")

    # ---- geometry (computed once: the engine reads it at every step; read-only) -------------
    @cached_property
    def link_ends_m(self) -> FloatArray:
        """Downstream end of each link, m from the corridor start."""
        return _frozen(np.cumsum(np.asarray(self.link_lengths_m, dtype=np.float64)))

    @cached_property
    def link_starts_m(self) -> FloatArray:
        """Upstream end of each link."""
        return _frozen(self.link_ends_m - np.asarray(self.link_lengths_m, dtype=np.float64))

    @property
    def length_m(self) -> float:
        """Total corridor length."""
        return float(sum(self.link_lengths_m))

    def link_of(self, position_m: FloatArray) -> IntArray:
        """Index of the link of each position (a link owns [start, end)), clipped to the last."""
        ends = self.link_ends_m
        idx = np.searchsorted(ends, position_m, side="right").astype(np.int64)
        return np.minimum(idx, ends.size - 1)

    def on_ramp_lane(self, index: int) -> int:
        """Lane number of on-ramp `index` (-1, -2, ...)."""
        return -(index + 1)

    @cached_property
    def ramp_start_m(self) -> FloatArray:
        """Start of each on-ramp's acceleration lane (its link's start)."""
        starts = self.link_starts_m
        return _frozen(np.array([starts[r.link] for r in self.on_ramps], dtype=np.float64))

    @cached_property
    def ramp_end_m(self) -> FloatArray:
        """End of each on-ramp's acceleration lane: entering vehicles must have merged by here."""
        lengths = np.array([r.length_m for r in self.on_ramps], dtype=np.float64)
        return _frozen(self.ramp_start_m + lengths)

    # ---- origins and destinations -------------------------------------------------------------
    @property
    def origins(self) -> tuple[str, ...]:
        """Origin names; a vehicle's origin is an index into this (0 = START)."""
        return (START, *(r.name for r in self.on_ramps))

    @property
    def destinations(self) -> tuple[str, ...]:
        """Destination names; a vehicle's destination is an index into this (last = END)."""
        return (*(r.name for r in self.off_ramps), END)

    @cached_property
    def destination_position_m(self) -> FloatArray:
        """Where each destination is reached: the diverge (its link's end) or the corridor end."""
        ends = self.link_ends_m
        at = [*(ends[r.link] for r in self.off_ramps), self.length_m]
        return _frozen(np.array(at, dtype=np.float64))

    def origin_position_m(self, origin: int) -> float:
        """Where an origin's vehicles enter: 0, or the start of the acceleration lane."""
        return 0.0 if origin == 0 else float(self.ramp_start_m[origin - 1])

    def reachable(self, origin: int, destination: int) -> bool:
        """A destination lies downstream of the origin (an exit at the end of the ramp's link or
        later; the corridor end always)."""
        if destination == len(self.off_ramps) or origin == 0:
            return True
        return self.off_ramps[destination].link >= self.on_ramps[origin - 1].link
