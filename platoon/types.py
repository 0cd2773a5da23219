"""Boundary types of the core: what a vehicle knows and says, independent of ROS.

These dataclasses are what `platoon_msgs_py` converts ROS messages to and from; the vectorised
core works on numpy arrays and uses these only at its edges (one CAV, one command, one snapshot).
Positions are of the front bumper along the lane, from the road's start (frame ``road``), in m.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray


class Role(IntEnum):
    """A vehicle's part in platooning (the values are the wire values of the messages)."""

    NONE = 0  #: a non-connected vehicle, or a CAV not yet assigned
    LEADER = 1  #: leads a platoon (possibly of one); drives by the RPA model
    FOLLOWER = 2  #: platoon member behind the leader; drives by the time-gap controller
    JOINING = 3  #: catching up with a platoon ahead, at most catch-up speed for a limited time


_LEADER, _FOLLOWER, _JOINING = int(Role.LEADER), int(Role.FOLLOWER), int(Role.JOINING)


def controlled_mask(
    role: NDArray[np.int64], link_head: NDArray[np.bool_] | None = None
) -> NDArray[np.bool_]:
    """Platoon followers and joiners, and leaders that head a platoon cut at a link end
    (`link_head`, `platoon.behaviour.formation`): the vehicles the controller drives (eq 13);
    the others (humans, leaders, CAVs alone) drive by the RPA (eq 10)."""
    mask: NDArray[np.bool_] = (role == _FOLLOWER) | (role == _JOINING)
    if link_head is not None:
        mask |= link_head & (role == _LEADER)
    return mask


class VehicleClass(IntEnum):
    """The paper's two classes of the same car."""

    HUMAN = 0  #: class 1: non-CACC, driven by the RPA car-following model
    CAV = 1  #: class 2: connected automated vehicle, may form and join platoons


class LinkMode(IntEnum):
    """What a CAV drives on (`platoon.behaviour.degradation`; wire values of the messages)."""

    COOPERATIVE = 0  #: fresh V2V of the vehicle ahead, or none needed
    RADAR = 1  #: V2V stale or lost: radar only, the radar time gap, not in a platoon
    SAFE_STOP = 2  #: radar lost too: braking to a stop, hazard lights on
    FALLBACK = 3  #: the platform's watchdog brakes it (its controller missed its deadline)


class CommandKind(IntEnum):
    """Coordinator commands (wire values of PlatoonCommand.kind)."""

    JOIN = 1  #: catch up with and join behind `target_vehicle_id`
    LEAD = 2  #: lead platoon `platoon_id` (a new one if it has no members yet)
    LEAVE = 3  #: leave the platoon and drive alone
    CHANGE_LANE = 4  #: move to `target_lane`
    FOLLOW = 5  #: joined: follow in platoon `platoon_id` at the platoon's speed


@dataclass(frozen=True)
class Beacon:
    """The V2V state a CAV broadcasts every step."""

    vehicle_id: int
    lane: int  #: 0 = rightmost main lane; -1 - r = on-ramp r's acceleration lane
    position_m: float
    speed_mps: float
    accel_mps2: float
    length_m: float
    platoon_id: int  #: 0 = in no platoon
    platoon_index: int  #: 0 = leader, 1 = first follower, ...
    role: Role
    seq: int  #: per-sender sequence number, +1 per beacon
    stamp_s: float  #: sim time of the state, s
    step: int  #: sim step index of the state (lockstep key)
    link_mode: LinkMode = LinkMode.COOPERATIVE  #: what it drives on; hazard lights from SAFE_STOP
    distrusted_id: int = 0  #: a vehicle ahead whose beacons it distrusts (drives on radar); 0 none


@dataclass(frozen=True)
class Sensing:
    """On-board sensing of the vehicle ahead in the same lane, as a radar gives it (the end of an
    acceleration lane is a stopped obstacle: valid, `ahead_id` 0)."""

    vehicle_id: int  #: the sensing vehicle
    valid: bool  #: False when nothing is in range ahead; the other fields are then meaningless
    ahead_id: int  #: 0: a stopped obstacle, not a vehicle
    gap_m: float  #: bumper-to-bumper distance, m
    spacing_m: float  #: front-to-front distance x_{n-1} - x_n (the paper's spacing), m
    ahead_speed_mps: float
    ahead_accel_mps2: float
    stamp_s: float
    step: int
    own_position_m: float = 0.0  #: the vehicle's own localisation (used at spawn and in real time)
    own_speed_mps: float = 0.0
    hold: bool = False  #: an incident: brake to `hold_speed_mps` now, as hard as it takes
    hold_speed_mps: float = 0.0
    command_seq: int = 0  #: lockstep: commands the coordinator has sent this vehicle so far
    on_road: bool = True  #: False once: the vehicle has left the road; its node may stop
    own_lane: int = 0  #: the vehicle's lane (as `Beacon.lane`), from its localisation
    speed_cap_mps: float = float("inf")  #: the world's lane-change layer caps the speed (inf: no)
    #: the vehicle ahead is a live CAV that beaconed this step's state (lockstep: wait for it)
    ahead_connected: bool = False
    #: the platform's watchdog drives: take the own state from here, and beacon it, to hand back
    fallback: bool = False


@dataclass(frozen=True)
class Command:
    """A coordinator command to one CAV."""

    vehicle_id: int
    kind: CommandKind
    platoon_id: int
    target_vehicle_id: int  #: JOIN: the vehicle to join behind
    target_lane: int  #: CHANGE_LANE: the lane to move to
    catchup_speed_mps: float  #: JOIN: speed cap while catching up
    catchup_timeout_s: float  #: JOIN: after this long without joining, lead a new platoon
    seq: int  #: per-vehicle command number, 1, 2, ...
    stamp_s: float
    platoon_index: int = 0  #: the vehicle's place in the platoon, 0 = leader


@dataclass(frozen=True)
class FormationStep:
    """Lockstep barrier: the coordinator has decided step `step`; these vehicles got commands."""

    step: int
    stamp_s: float
    vehicle_ids: tuple[int, ...]
    command_seqs: tuple[int, ...]  #: the seq of the last command each of them was sent


class EventKind(IntEnum):
    """What a WorldEvent reports."""

    TAKEOVER = 1  #: a CAV stopped answering; the world drives it as a non-connected vehicle
    COLLISION = 2
    ENTER = 3
    EXIT = 4
    RADAR = 5  #: a CAV's V2V link degraded: radar-only control, out of its platoon
    COOPERATIVE = 6  #: it recovered: cooperative control again
    SAFE_STOP = 7  #: its radar was lost too: a safe stop, hazard lights on
    FALLBACK = 8  #: its controller missed the deadline: the platform's watchdog brakes it
    HANDBACK = 9  #: its controller took over again from the watchdog's state
    REJECTED = 10  #: messages refused at the world (signature, replay, implausible): by reason
    MISBEHAVIOUR = 11  #: a sender lies with a valid key: a CAV distrusts it, or it equivocates


@dataclass(frozen=True)
class WorldEvent:
    """Something the world wants in the record."""

    step: int
    stamp_s: float
    kind: EventKind
    vehicle_id: int
    detail: str


@dataclass(frozen=True)
class PlatoonStatus:
    """One platoon as the coordinator sees it."""

    platoon_id: int
    leader_id: int
    member_ids: tuple[int, ...]  #: front to back, leader first
    lane: int
    speed_mps: float  #: platoon (leader) speed
    max_size: int
    stamp_s: float


@dataclass(frozen=True)
class VehicleParams:
    """The parameters a CAV node announces it runs with (latched, one per vehicle)."""

    vehicle_id: int
    mass_kg: float  #: vehicle mass (eqs 1-6)
    power_kw: float  #: engine power (eq 1)
    time_gap_s: float  #: the controller's desired time gap h_des (eq 11)
    gain_per_s: float  #: the controller's gain lambda (eq 12)
    stamp_s: float  #: sim time of the announcement


def _empty_f() -> NDArray[np.float64]:
    return np.zeros(0)


def _empty_i() -> NDArray[np.int64]:
    return np.zeros(0, dtype=np.int64)


@dataclass
class WorldSnapshot:
    """Ground truth of every vehicle on the road at one step (parallel arrays)."""

    step: int = 0
    stamp_s: float = 0.0
    collisions: int = 0  #: collisions so far in the run
    vehicle_id: NDArray[np.int64] = field(default_factory=_empty_i)
    vehicle_class: NDArray[np.int64] = field(default_factory=_empty_i)
    lane: NDArray[np.int64] = field(default_factory=_empty_i)
    position_m: NDArray[np.float64] = field(default_factory=_empty_f)
    speed_mps: NDArray[np.float64] = field(default_factory=_empty_f)
    accel_mps2: NDArray[np.float64] = field(default_factory=_empty_f)
    length_m: NDArray[np.float64] = field(default_factory=_empty_f)
    platoon_id: NDArray[np.int64] = field(default_factory=_empty_i)
    role: NDArray[np.int64] = field(default_factory=_empty_i)
    fuel_rate_lps: NDArray[np.float64] = field(default_factory=_empty_f)
    link_mode: NDArray[np.int64] = field(default_factory=_empty_i)
