"""Lane-change and merging models: Protocols (`base`), MOBIL, cooperative merging.

A scenario names its models (`lane_change.model`, `lane_change.merging`); a user's own model
implements `LaneChangeModel` or `MergeModel` and is added to the tables below.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType

from platoon.behaviour.lanechange.base import LaneChangeModel, MergeModel
from platoon.behaviour.lanechange.merging import CooperativeMerging, NoMerging
from platoon.behaviour.lanechange.mobil import Mobil

#: Lane-change models by the name a scenario uses.
LANE_CHANGE_MODELS: Mapping[str, Callable[[], LaneChangeModel]] = MappingProxyType(
    {"mobil": Mobil}
)
#: Merging models by the name a scenario uses.
MERGE_MODELS: Mapping[str, Callable[[], MergeModel]] = MappingProxyType(
    {"cooperative": CooperativeMerging, "none": NoMerging}
)
