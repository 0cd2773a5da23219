"""Platoon formation in the engine: `update_formation` lane by lane (mixed into `Simulation`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from platoon.behaviour.formation import FormationState, update_formation
from platoon.behaviour.guard import FAR_SPACING_M
from platoon.behaviour.planner import FleetPlanner
from platoon.engine.config import SimConfig
from platoon.model.params import Model
from platoon.road.corridor import Corridor
from platoon.road.traffic import Columns, Neighbours
from platoon.types import LinkMode, VehicleClass

_CAV, _COOPERATIVE = int(VehicleClass.CAV), int(LinkMode.COOPERATIVE)  # (enum lookups cost)


class FormationMixin:
    """Mixed into `Simulation`, which owns these attributes."""

    config: SimConfig
    model: Model
    corridor: Corridor
    planner: FleetPlanner
    platoon_lanes: tuple[int, ...]
    _next_platoon_id: int
    _platoon_sizes: NDArray[np.int64] | None  #: `FormationState.sizes`, kept across steps
    _v: Columns

    @property
    def time_s(self) -> float:  # `BookingMixin`'s (the MRO puts it first)
        raise NotImplementedError

    def form_platoons(self, nb: Neighbours) -> None:
        """`update_formation` on each platooning lane, front first; in per-link mode the vehicle
        ahead on another link does not count, so a platoon never spans a link end (the vehicle
        behind the cut heads a new platoon, `link_head`)."""
        now = self.time_s
        if not self.platoon_lanes:
            return
        s, m = self._v, self.model
        lane, x, v = s["lane"], s["position_m"], s["speed_mps"]
        per_link = self.config.policy.per_link
        uniform = len(self.planner.planners) == 1
        for ln in self.platoon_lanes:
            lo, hi = int(lane.searchsorted(ln)), int(lane.searchsorted(ln + 1))
            if hi == lo:
                continue
            # Front first: reversed views, so the rules update the table in place.
            front = slice(hi - 1, lo - 1 if lo > 0 else None, -1)
            k = hi - lo
            ahead = np.arange(k, dtype=np.int64) - 1
            spacing = nb.spacing_m[front]  # FAR_SPACING_M, own speed where none ahead
            ahead_v = nb.ahead_speed_mps[front]
            speed = v[front]
            cut_off = None
            if per_link:  # the links of this lane's vehicles only
                li = self.corridor.link_of(x[lo:hi])[::-1]
                cut = np.flatnonzero(li[1:] != li[:-1]) + 1
                if cut.size:
                    spacing, ahead_v = spacing.copy(), ahead_v.copy()
                    ahead[cut], spacing[cut], ahead_v[cut] = -1, FAR_SPACING_M, speed[cut]
                    cut_off = np.zeros(k, bool)
                    cut_off[cut] = True
            state = FormationState(
                s["role"][front],
                s["platoon_id"][front],
                s["join_since_s"][front],
                s["retry_at_s"][front],
                self._next_platoon_id,
                self._platoon_sizes,
                s["link_head"][front],
            )
            update_formation(
                state,
                now,
                s["vehicle_class"][front] == _CAV,
                ahead,
                spacing,
                speed,
                ahead_v,
                m,
                None if uniform else self.planner.time_gap_s(s["group"][front]),
                s["link_mode"][front] == _COOPERATIVE,
                compiled=True,
                cut=cut_off,
            )
            self._next_platoon_id, self._platoon_sizes = state.next_platoon_id, state.sizes
