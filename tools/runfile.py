"""A run's recording on disk: ``run.mcap`` and ``metadata.yaml``, written, read and repaired.

ROS-free (no rclpy): the recorder node writes through :class:`RunWriter`, replay and render
read through :class:`RunReader`, and :func:`repair` mends a recording whose recorder died
(``python -m tools.runfile RUN_DIR`` on the command line, :func:`main`).

``run.mcap`` follows the MCAP ``ros2`` profile: channels with message encoding ``cdr`` and the
metadata ``offered_qos_profiles`` (the YAML rosbag2 writes) and ``topic_type_hash``; schemas
``ros2msg``, named ``pkg/msg/Type``, holding the ``.msg`` text and its dependencies
(:func:`platoon_msgs_py.decode.ros2msg_schema`). The file is chunked (zstd), indexed and has a
summary once closed. Schemas and channels are written inside the first chunk that uses them,
so every complete chunk can be read on its own: a file cut short (SIGKILL, power loss) reads
up to its last complete chunk (:func:`iter_unfinished`).

``metadata.yaml`` is rosbag2's (version 9, storage ``mcap``), so ``rosbags.highlevel.AnyReader``
and ``ros2 bag info`` accept the run directory. Its QoS lists are the channels'
``offered_qos_profiles`` parsed (rosbag2 writes them structured from version 9 on).

:mod:`tools.runfile_writer` writes, :mod:`tools.runfile_reader` reads, and this module
re-exports both and repairs.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from mcap.reader import SeekingReader
from mcap.records import Channel, Schema

from platoon.errors import UsageError
from tools.cli import usage_errors
from tools.runfile_reader import RUN_MCAP, RunReader, iter_unfinished, run_mcap_path
from tools.runfile_writer import (
    METADATA_YAML,
    ChannelStats,
    RunSummary,
    RunWriter,
    metadata_dict,
    write_metadata,
)

__all__ = [
    "METADATA_YAML",
    "RUN_MCAP",
    "RunReader",
    "RunWriter",
    "iter_unfinished",
    "main",
    "metadata_dict",
    "repair",
    "run_mcap_path",
    "write_metadata",
]


def repair(run_dir: str | os.PathLike[str]) -> int:
    """Make a run directory whose recorder died readable again; returns the messages kept.

    An unfinished ``run.mcap`` (no footer) is rewritten into a complete, indexed one holding
    every message that can be read (up to the last complete chunk); ``metadata.yaml`` is
    regenerated. A finished ``run.mcap`` is left as it is and only ``metadata.yaml`` is
    (re)written. Raises :class:`platoon.errors.RecordingError` if there is no recording.
    """
    directory = Path(run_dir)
    path = directory / RUN_MCAP
    reader = RunReader(path)
    if reader.finished:
        summary = RunSummary(file_name=RUN_MCAP)
        start: int | None = None
        end = 0
        for cid, channel in reader.channels.items():
            summary.channels.append(
                ChannelStats(
                    channel.topic,
                    reader.msgtype(channel),
                    dict(channel.metadata),
                    reader.message_counts.get(cid, 0),
                )
            )
        with path.open("rb") as f:
            stats = SeekingReader(f).get_summary()
            if stats is not None and stats.statistics is not None and reader.message_count:
                start = stats.statistics.message_start_time
                end = stats.statistics.message_end_time
        summary.start_ns = start or 0
        summary.end_ns = max(end, summary.start_ns)
        summary.channels = [c for c in summary.channels if c.count]
        write_metadata(directory, summary)
        return summary.message_count

    tmp = directory / f".{RUN_MCAP}.repair"
    writer = RunWriter(tmp, overwrite=True, file_name=RUN_MCAP)
    try:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        new_ids: dict[int, int] = {}
        for record in iter_unfinished(path):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            else:
                known = new_ids.get(record.channel_id)
                if known is None:
                    source = channels.get(record.channel_id)
                    if source is None:
                        continue  # a message without its channel: cannot be decoded
                    schema = schemas.get(source.schema_id)
                    known = writer.add_raw_channel(
                        source.topic,
                        schema.name if schema else "",
                        schema.encoding if schema else "",
                        schema.data if schema else b"",
                        dict(source.metadata),
                    )
                    new_ids[record.channel_id] = known
                writer.write(
                    known,
                    record.log_time,
                    record.data,
                    publish_time_ns=record.publish_time,
                    sequence=record.sequence,
                )
        summary = writer.close(metadata=False)
    except BaseException:
        if not writer.closed:
            writer.close(metadata=False)
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
    write_metadata(directory, summary)
    return summary.message_count


@usage_errors
def main(argv: list[str] | None = None) -> int:
    """``repair RUN_DIR``: mend a run whose recorder died; prints the messages kept."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1 or args[0].startswith("-"):
        raise UsageError("usage: repair RUN_DIR")
    try:
        kept = repair(args[0])  # a missing or unreadable recording: RecordingError
    except OSError as exc:
        raise UsageError(f"{args[0]}: {exc.strerror or exc}") from None
    print(f"repair: {kept} messages kept in {Path(args[0]) / RUN_MCAP}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
