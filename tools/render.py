"""Render a recorded run into a Rerun recording, ``RUN_DIR/run.rrd``. ROS-free (no rclpy).

Run: ``python -m tools.render RUN_DIR [--out PATH]``; prints the path written. Open it with
``rerun RUN_DIR/run.rrd``.

From every ``/world/state`` (the ground truth of each step; a step the world sent more than once
counts once, its last copy), on the ``sim_time`` duration timeline (the message's header stamp):

- ``road/vehicles``: a bird's-eye view of the road as ``Boxes2D``, to scale: x is the position
  along the road (the box spans rear to front bumper), y the lane times :data:`LANE_WIDTH_M`;
  non-CAVs grey, CAVs coloured by platoon id from :data:`PALETTE` (a CAV in no platoon:
  :data:`SOLO_CAV`); labels are the vehicle ids. ``road/lanes`` (static) marks the lanes.
- ``vehicles/<id>/speed_mps``, ``accel_mps2``, ``fuel_rate_lps``: every vehicle, every step;
  ``gap_m``: bumper gap to the vehicle ahead in the same lane (when there is one);
  ``spacing_error_m``: e = spacing - s_j - h_des v of CAVs that are FOLLOWER or JOINING, with
  s_j and each vehicle's h_des from ``RUN_DIR/scenario.yaml`` (:func:`platoon.scenario.load`:
  its fleet) and the parameters each CAV node announced (``/vehicle_<id>/params``), else
  the defaults of :mod:`platoon.model.params`. All ``rr.Scalars``, sent a column per series.
- ``events``: takeovers, collisions, degradations (radar-only, recovered, safe stop), the
  watchdog's fallbacks and hand-backs from ``/world/events`` as ``rr.TextLog``.

The default blueprint puts the road on top and a time-series view per quantity below, each
showing the whole run (:data:`WHOLE_RUN`; the viewer would show 30 s around the time cursor,
which opens at the end of the run, where everyone has left).
Everything is sent in columns (``rr.send_columns``), so a long run with many vehicles renders
in seconds. An unfinished ``run.mcap`` (recorder killed) is read up to its last complete chunk,
with one line on stderr saying so; one without a single step is refused (exit 2).
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

from platoon.engine import SimConfig
from platoon.errors import RecordingError, UsageError
from platoon.model.params import Model
from platoon.types import EventKind, VehicleClass, controlled_mask
from platoon_msgs_py import decode
from platoon_msgs_py.channels import VEHICLE_PARAMS, WORLD_EVENTS, WORLD_STATE, of_topic
from tools.cli import ArgumentParser, usage_errors
from tools.runfile import RunReader

__all__ = [
    "LANE_WIDTH_M",
    "PALETTE",
    "Frames",
    "ahead",
    "main",
    "read_run",
    "render",
    "spacing_error",
]

APPLICATION_ID: Final = "platoon"
TIMELINE: Final = "sim_time"
LANE_WIDTH_M: Final = 3.7
"""Lateral pitch of the lanes in the road view, m (a freeway lane)."""
CAR_WIDTH_M: Final = 1.8
GREY: Final = (150, 150, 150, 255)
SOLO_CAV: Final = (240, 240, 240, 255)
PALETTE: Final = (
    (31, 119, 180, 255),
    (255, 127, 14, 255),
    (44, 160, 44, 255),
    (214, 39, 40, 255),
    (148, 103, 189, 255),
    (140, 86, 75, 255),
    (227, 119, 194, 255),
    (188, 189, 34, 255),
    (23, 190, 207, 255),
)
"""Platoon colours (platoon id modulo the palette), the tab10 colours without grey."""

SERIES: Final = ("speed_mps", "gap_m", "spacing_error_m", "accel_mps2", "fuel_rate_lps")
_TITLES: Final = {
    "speed_mps": "speed (m/s)",
    "gap_m": "gap to the vehicle ahead (m)",
    "spacing_error_m": "spacing error e (m)",
    "accel_mps2": "acceleration (m/s²)",
    "fuel_rate_lps": "fuel rate (L/s)",
}

WHOLE_RUN: Final = rr.TimeRange(
    start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
)
"""What the time-series views show (and query): the whole run, wherever the time cursor is."""

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Frames:
    """Every ``/world/state`` of a run as flat arrays: one row per vehicle per step."""

    step_ns: IntArray  #: sim time of each step (header stamp), ns
    counts: IntArray  #: vehicles of each step (rows per step)
    step_of_row: IntArray  #: index into step_ns of each row
    vehicle_id: IntArray
    vehicle_class: IntArray
    lane: IntArray
    position_m: FloatArray
    speed_mps: FloatArray
    accel_mps2: FloatArray
    length_m: FloatArray
    platoon_id: IntArray
    role: IntArray
    fuel_rate_lps: FloatArray

    @property
    def rows(self) -> int:
        """Vehicle-steps."""
        return int(self.vehicle_id.size)


@dataclass(frozen=True)
class Event:
    """A takeover or a collision."""

    stamp_ns: int
    step: int
    kind: int
    vehicle_id: int
    detail: str


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def read_run(run_dir: Path) -> tuple[Frames, list[Event]]:
    """The world states and the takeover/collision events of a recording."""
    reader = RunReader(run_dir)
    wanted = [WORLD_STATE.topic, WORLD_EVENTS.topic]
    fields: dict[str, list[Any]] = {f.name: [] for f in WORLD_STATE.message.parallel}
    stamps: list[int] = []
    counts: list[int] = []
    events: list[Event] = []
    index_of_step: dict[int, int] = {}
    for channel, message in reader.messages(wanted):
        msgtype = reader.msgtype(channel)
        if channel.topic == WORLD_STATE.topic:
            msg: Any = decode.deserialize(message.data, msgtype)
            n = int(len(msg.vehicle_id))
            if any(len(getattr(msg, name)) != n for name in fields):
                continue  # not parallel arrays: a malformed state, skipped
            k = index_of_step.get(int(msg.step))
            if k is not None:  # the world sent this step again (a lockstep retry): keep the last
                stamps[k] = _stamp_ns(msg)
                counts[k] = n
                for name, parts in fields.items():
                    parts[k] = np.asarray(getattr(msg, name))
                continue
            index_of_step[int(msg.step)] = len(stamps)
            stamps.append(_stamp_ns(msg))
            counts.append(n)
            for name, parts in fields.items():
                parts.append(np.asarray(getattr(msg, name)))
        else:
            ev: Any = decode.deserialize(message.data, msgtype)
            if int(ev.kind) in SHOWN_EVENTS:
                events.append(
                    Event(
                        _stamp_ns(ev),
                        int(ev.step),
                        int(ev.kind),
                        int(ev.vehicle_id),
                        str(ev.detail),
                    )
                )

    def cat(name: str, dtype: Any) -> Any:
        parts = fields[name]
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)

    count_arr = np.asarray(counts, dtype=np.int64)
    frames = Frames(
        step_ns=np.asarray(stamps, dtype=np.int64),
        counts=count_arr,
        step_of_row=np.repeat(np.arange(count_arr.size, dtype=np.int64), count_arr),
        vehicle_id=cat("vehicle_id", np.int64),
        vehicle_class=cat("vehicle_class", np.int64),
        lane=cat("lane", np.int64),
        position_m=cat("position_m", np.float64),
        speed_mps=cat("speed_mps", np.float64),
        accel_mps2=cat("accel_mps2", np.float64),
        length_m=cat("length_m", np.float64),
        platoon_id=cat("platoon_id", np.int64),
        role=cat("role", np.int64),
        fuel_rate_lps=cat("fuel_rate_lps", np.float64),
    )
    return frames, events


def ahead(frames: Frames) -> tuple[FloatArray, FloatArray]:
    """Gap (bumper to bumper) and spacing (front to front) to the vehicle ahead in the same
    lane, per row; NaN for the first vehicle of its lane."""
    order = np.lexsort((frames.position_m, frames.step_of_row * 256 + frames.lane))
    pos = frames.position_m[order]
    length = frames.length_m[order]
    key_step = frames.step_of_row[order]
    key_lane = frames.lane[order]
    gap_sorted = np.full(order.size, np.nan)
    spacing_sorted = np.full(order.size, np.nan)
    if order.size > 1:
        same = (key_step[1:] == key_step[:-1]) & (key_lane[1:] == key_lane[:-1])
        spacing = pos[1:] - pos[:-1]
        gap = spacing - length[1:]
        spacing_sorted[:-1] = np.where(same, spacing, np.nan)
        gap_sorted[:-1] = np.where(same, gap, np.nan)
    gap_m = np.empty(order.size)
    spacing_m = np.empty(order.size)
    gap_m[order] = gap_sorted
    spacing_m[order] = spacing_sorted
    return gap_m, spacing_m


def spacing_error(
    frames: Frames, spacing_m: FloatArray, s_j: float, h_des: float | FloatArray
) -> FloatArray:
    """Eq 11 (:func:`platoon.behaviour.controller.spacing_error_m`), e = spacing - s_j - h_des v,
    per row for CAVs that are FOLLOWER or JOINING and have a vehicle ahead in their lane; NaN
    elsewhere."""
    from platoon.behaviour.controller import spacing_error_m

    controlled = (
        (frames.vehicle_class == VehicleClass.CAV)
        & controlled_mask(frames.role)
        & np.isfinite(spacing_m)
    )
    error = np.asarray(spacing_error_m(spacing_m, frames.speed_mps, s_j, h_des), dtype=np.float64)
    return np.where(controlled, error, np.nan)


def controller_params(run_dir: Path) -> tuple[SimConfig | None, float | None]:
    """The run's configuration from ``scenario.yaml`` if present (None: the defaults), and its
    road length (None if unknown)."""
    path = run_dir / "scenario.yaml"
    if path.is_file():
        from platoon.scenario import ScenarioError, load

        try:
            config = load(path)
        except ScenarioError as exc:
            print(f"render: warning: {exc}; using the default s_j and h_des", file=sys.stderr)
        else:
            return config, config.corridor.length_m
    return None, None


def time_gap_per_row(run_dir: Path, frames: Frames, config: SimConfig | None) -> FloatArray:
    """Each row's h_des: its vehicle's own (`SimConfig.model_of`: the scenario's fleet), with
    what its CAV node announced on ``/vehicle_<id>/params`` on top (the one source of truth)."""
    from platoon.engine import announced

    reader = RunReader(run_dir)
    wanted = [t for t in reader.topics if of_topic(t) is VEHICLE_PARAMS]
    params = {}
    for channel, message in reader.messages(wanted):
        msg: Any = decode.deserialize(message.data, reader.msgtype(channel))
        params[int(msg.vehicle_id)] = VEHICLE_PARAMS.from_msg(msg, validate=False)
    base = config.model if config is not None else Model()
    keys, row_key = np.unique(
        np.stack((frames.vehicle_id, frames.vehicle_class)), axis=1, return_inverse=True
    )
    gaps = np.empty(keys.shape[1])
    for k, (vid, cls) in enumerate(keys.T.tolist()):
        model = config.model_of(vid, cls) if config is not None else base
        if vid in params:
            model = announced(model, params[vid]).apply(model)
        gaps[k] = model.controller.time_gap_s
    return np.asarray(gaps[row_key.reshape(-1)], dtype=np.float64)


def _run_id(run_dir: Path) -> str:
    summary = run_dir / "summary.json"
    if summary.is_file():
        try:
            run_id = json.loads(summary.read_text(encoding="utf-8")).get("run_id")
        except (OSError, ValueError, AttributeError):
            run_id = None
        if isinstance(run_id, str) and run_id:
            return run_id
    name = run_dir.resolve().name  # a run being built is `.<run_id>.partial`
    return name.removeprefix(".").removesuffix(".partial")


def colors(frames: Frames) -> NDArray[np.uint8]:
    """RGBA per row: grey for non-CAVs, the platoon's palette colour for CAVs."""
    palette = np.asarray(PALETTE, dtype=np.uint8)
    out = np.empty((frames.rows, 4), dtype=np.uint8)
    out[:] = GREY
    cav = frames.vehicle_class == VehicleClass.CAV
    out[cav] = SOLO_CAV
    in_platoon = cav & (frames.platoon_id > 0)
    out[in_platoon] = palette[frames.platoon_id[in_platoon] % len(palette)]
    return out


def blueprint(
    vehicle_ids: list[int], x_range: tuple[float, float], lanes: int, ramps: int = 0
) -> rrb.Blueprint:
    """Road view on top, one time-series view per quantity (and the events) below."""
    views: list[Any] = [
        rrb.TimeSeriesView(
            name=_TITLES[series],
            origin="/vehicles",
            contents=[f"+ /vehicles/{v}/{series}" for v in vehicle_ids] or "$origin/**",
            axis_x=rrb.TimeAxis(view_range=WHOLE_RUN),  # the viewer's own: +-30 s of the cursor
            time_ranges=rrb.VisibleTimeRange(TIMELINE, start=WHOLE_RUN.start, end=WHOLE_RUN.end),
        )
        for series in SERIES
    ]
    views.append(rrb.TextLogView(name="events", origin="/events"))
    road = rrb.Spatial2DView(
        name="road (bird's eye, x along the road, y lanes)",
        origin="/road",
        visual_bounds=rrb.VisualBounds2D(
            x_range=x_range,
            y_range=(-(ramps + 1) * LANE_WIDTH_M, max(lanes, 1) * LANE_WIDTH_M),
        ),
    )
    return rrb.Blueprint(
        rrb.Vertical(road, rrb.Grid(*views, grid_columns=3), row_shares=[1, 2]),
        rrb.TimePanel(timeline=TIMELINE),
        collapse_panels=False,
    )


def _times(ns: IntArray) -> rr.TimeColumn:
    return rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))


def _log_road(rec: rr.RecordingStream, frames: Frames, road_length_m: float) -> None:
    lanes = int(frames.lane.max()) + 1 if frames.rows else 1
    strips = [
        [[0.0, (k - 0.5) * LANE_WIDTH_M], [road_length_m, (k - 0.5) * LANE_WIDTH_M]]
        for k in range(lanes + 1)
    ]
    # An on-ramp's acceleration lane (lane -1 - r, drawn right of lane 0): its outer edge where
    # vehicles drove on it.
    for lane in sorted({int(v) for v in frames.lane[frames.lane < 0].tolist()}):
        x = frames.position_m[frames.lane == lane]
        y = (lane - 0.5) * LANE_WIDTH_M
        strips.append([[float(x.min()) - CAR_WIDTH_M, y], [float(x.max()), y]])
    rec.log(
        "road/lanes",
        rr.LineStrips2D(strips, colors=[(90, 90, 90, 255)], radii=rr.Radius.ui_points(0.5)),
        static=True,
    )
    if not frames.rows:
        return
    centers = np.column_stack(
        (frames.position_m - frames.length_m / 2.0, frames.lane * LANE_WIDTH_M)
    )
    half_sizes = np.column_stack((frames.length_m / 2.0, np.full(frames.rows, CAR_WIDTH_M / 2.0)))
    labels = frames.vehicle_id.astype(str)
    rec.send_columns(
        "road/vehicles",
        indexes=[_times(frames.step_ns)],
        columns=rr.Boxes2D.columns(
            centers=centers, half_sizes=half_sizes, colors=colors(frames), labels=labels
        ).partition(frames.counts),
    )


def _log_series(
    rec: rr.RecordingStream, frames: Frames, s_j: float, h_des: float | FloatArray
) -> list[int]:
    gap_m, spacing_m = ahead(frames)
    values = {
        "speed_mps": frames.speed_mps,
        "gap_m": gap_m,
        "spacing_error_m": spacing_error(frames, spacing_m, s_j, h_des),
        "accel_mps2": frames.accel_mps2,
        "fuel_rate_lps": frames.fuel_rate_lps,
    }
    time_ns = frames.step_ns[frames.step_of_row]
    order = np.argsort(frames.vehicle_id, kind="stable")  # rows are in time order already
    ids = frames.vehicle_id[order]
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]]) if ids.size else np.zeros(0, int)
    ends = np.r_[starts[1:], ids.size]
    sorted_time = time_ns[order]
    sorted_values = {k: v[order] for k, v in values.items()}
    vehicle_ids: list[int] = []
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        vid = int(ids[a])
        vehicle_ids.append(vid)
        t = sorted_time[a:b]
        for series, v in sorted_values.items():
            part = v[a:b]
            keep = np.isfinite(part)
            if not keep.any():
                continue
            rec.send_columns(
                f"vehicles/{vid}/{series}",
                indexes=[_times(t[keep])],
                columns=rr.Scalars.columns(scalars=part[keep]),
            )
    return vehicle_ids


#: The events the view shows (entering and leaving are in the road view already).
SHOWN_EVENTS = frozenset(EventKind) - {EventKind.ENTER, EventKind.EXIT}
_INFO = {EventKind.COOPERATIVE, EventKind.HANDBACK}


def _log_events(rec: rr.RecordingStream, events: list[Event]) -> None:
    if not events:
        return
    text = [
        f"step {e.step}: {EventKind(e.kind).name.lower().replace('_', ' ')} of vehicle "
        f"{e.vehicle_id}" + (f": {e.detail}" if e.detail else "")
        for e in events
    ]
    level = [
        "ERROR" if e.kind == EventKind.COLLISION else "INFO" if e.kind in _INFO else "WARN"
        for e in events
    ]
    rec.send_columns(
        "events",
        indexes=[_times(np.asarray([e.stamp_ns for e in events], dtype=np.int64))],
        columns=rr.TextLog.columns(text=text, level=level),
    )


def _check_usable(run_dir: Path, frames: Frames) -> None:
    """A cut-short recording gets one line on what was read and how to finish it; one with no
    step at all is a `RecordingError` (exit 2)."""
    reader = RunReader(run_dir)
    steps = int(frames.step_ns.size)
    if steps == 0:
        why = f" ({reader.path.name} {reader.cut})" if reader.cut else ""
        raise RecordingError(f"{reader.path}: nothing to render: no {WORLD_STATE.topic}{why}")
    if not reader.finished:
        print(
            f"render: read {steps} of an unknown number of steps; {reader.repair_hint()}",
            file=sys.stderr,
            flush=True,
        )


def render(run_dir: Path, out: Path | None = None) -> Path:
    """Write the Rerun recording of a run (default ``RUN_DIR/run.rrd``); returns its path.

    Raises :class:`platoon.errors.RecordingError` if the run has no readable recording.
    """
    run_dir = Path(run_dir)
    out = Path(out) if out is not None else run_dir / "run.rrd"
    frames, events = read_run(run_dir)
    _check_usable(run_dir, frames)
    config, road_length_m = controller_params(run_dir)
    s_j = (config.model if config is not None else Model()).road.jam_spacing_m
    h_des = time_gap_per_row(run_dir, frames, config)
    if road_length_m is None:
        road_length_m = float(frames.position_m.max()) if frames.rows else 1000.0
    lanes = int(frames.lane.max()) + 1 if frames.rows else 1
    ramps = max(-int(frames.lane.min()), 0) if frames.rows else 0
    vehicle_ids = sorted(set(frames.vehicle_id.tolist()))
    bp = blueprint(vehicle_ids, (0.0, min(road_length_m, 600.0)), lanes, ramps)

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.partial")
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=_run_id(run_dir))
    try:
        rec.save(tmp, default_blueprint=bp)
        _log_road(rec, frames, road_length_m)
        _log_series(rec, frames, s_j, h_des)
        _log_events(rec, events)
        rec.flush()
    finally:
        rec.disconnect()
    os.replace(tmp, out)
    return out


@usage_errors
def main(argv: list[str] | None = None) -> int:
    """``render RUN_DIR [--out PATH]``: write the .rrd and print its path (exit 2 on bad input:
    a missing or unreadable recording is a `platoon.errors.RecordingError`)."""
    parser = ArgumentParser(
        prog="platoon render", description="Render a recorded run into run.rrd."
    )
    parser.add_argument("run", metavar="RUN_DIR", help="run directory with run.mcap")
    parser.add_argument("--out", metavar="PATH", help="output .rrd (default RUN_DIR/run.rrd)")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        path = render(Path(args.run), Path(args.out) if args.out else None)
    except OSError as exc:
        raise UsageError(f"{exc.filename or ''}: {exc.strerror or exc}") from None
    print(path, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
