"""Writing a run's recording: ``run.mcap`` (MCAP, ``ros2`` profile) and ``metadata.yaml``.

:class:`RunWriter` writes raw CDR messages, one channel per topic, with the channel metadata
``offered_qos_profiles`` and ``topic_type_hash`` and ``ros2msg`` schemas; chunks are zstd,
and schemas and channels go inside the first chunk that uses them, so every complete chunk can
be read on its own. :func:`write_metadata` writes ``metadata.yaml`` (version 9, storage
``mcap``) from a :class:`RunSummary`. The format as a whole: :mod:`tools.runfile`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Final

import yaml
from mcap.writer import CompressionType, Writer

from platoon_msgs_py import decode

METADATA_YAML: Final = "metadata.yaml"
"""File name of the rosbag2 metadata inside a run directory."""

PROFILE: Final = "ros2"
MESSAGE_ENCODING: Final = "cdr"
SCHEMA_ENCODING: Final = "ros2msg"
LIBRARY: Final = "platoon-recorder"
ROSBAG2_VERSION: Final = 9
DEFAULT_CHUNK_BYTES: Final = 1024 * 1024
"""A chunk is also closed when it reaches this size (uncompressed), as rosbag2's default."""


@dataclass
class ChannelStats:
    """One channel of a recording: its topic, type, metadata and messages written."""

    topic: str
    msgtype: str
    metadata: dict[str, str]
    count: int = 0


@dataclass
class RunSummary:
    """What :func:`write_metadata` needs to know about a closed recording."""

    file_name: str
    channels: list[ChannelStats] = field(default_factory=list)
    start_ns: int = 0
    end_ns: int = 0

    @property
    def message_count(self) -> int:
        """All messages of the recording."""
        return sum(c.count for c in self.channels)


class RunWriter:
    """Writes a ``ros2``-profile MCAP of raw CDR messages, one channel per topic.

    Log time and publish time are given per message (the recorder uses the sim time of the
    latest ``/clock``); the sequence is the message's index in its channel unless given.
    :meth:`flush` closes the chunk in progress and hands everything to the OS, so whatever was
    written before it survives the process being killed. :meth:`close` writes the summary
    (footer, indexes, statistics) and, unless told otherwise, ``metadata.yaml`` next to the file.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
        compression: CompressionType = CompressionType.ZSTD,
        overwrite: bool = False,
        file_name: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.file_name = file_name or self.path.name
        """The name ``metadata.yaml`` refers to (differs from the path's while repairing)."""
        self._stream: IO[bytes] = self.path.open("wb" if overwrite else "xb")
        self._writer = Writer(self._stream, chunk_size=chunk_bytes, compression=compression)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[int, ChannelStats] = {}
        self._start_ns: int | None = None
        self._end_ns = 0
        self._closed = False

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(c.count for c in self._channels.values())

    def add_channel(
        self,
        topic: str,
        msgtype: str,
        *,
        offered_qos_yaml: str,
        type_hash: str | None = None,
        schema_text: str | None = None,
    ) -> int:
        """Register a topic of type ``msgtype`` (``pkg/msg/Type``); returns its channel id.

        ``offered_qos_yaml`` is the ``offered_qos_profiles`` text (see
        :func:`platoon_msgs_py.qos.offered_qos_yaml`). The schema text and the type hash default
        to what :mod:`platoon_msgs_py.decode` generates for the type.
        """
        if schema_text is None:
            schema_text = decode.ros2msg_schema(msgtype)
        if type_hash is None:
            type_hash = decode.type_hash(msgtype)
        metadata = {"offered_qos_profiles": offered_qos_yaml}
        if type_hash:
            metadata["topic_type_hash"] = type_hash
        return self.add_raw_channel(
            topic, msgtype, SCHEMA_ENCODING, schema_text.encode("utf-8"), metadata
        )

    def add_raw_channel(
        self,
        topic: str,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        metadata: dict[str, str],
    ) -> int:
        """Register a channel with its schema and metadata as given (what :func:`repair` keeps)."""
        self._check_open()
        key = (schema_name, schema_encoding, bytes(schema_data))
        schema_id = self._schemas.get(key)
        if schema_id is None:
            schema_id = self._writer.register_schema(schema_name, schema_encoding, key[2])
            self._schemas[key] = schema_id
        channel_id = self._writer.register_channel(
            topic, MESSAGE_ENCODING, schema_id, metadata=dict(metadata)
        )
        self._channels[channel_id] = ChannelStats(topic, schema_name, dict(metadata))
        return channel_id

    def write(
        self,
        channel_id: int,
        log_time_ns: int,
        data: bytes,
        *,
        publish_time_ns: int | None = None,
        sequence: int | None = None,
    ) -> None:
        """Append one message (raw CDR bytes, exactly as received)."""
        stats = self._channels[channel_id]
        if sequence is None:
            sequence = stats.count & 0xFFFF_FFFF
        self._writer.add_message(
            channel_id=channel_id,
            log_time=log_time_ns,
            data=data,
            publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
            sequence=sequence,
        )
        stats.count += 1
        if self._start_ns is None or log_time_ns < self._start_ns:
            self._start_ns = log_time_ns
        if log_time_ns > self._end_ns:
            self._end_ns = log_time_ns

    def flush(self) -> None:
        """Close the chunk in progress (if it has messages) and flush the file to the OS."""
        if not self._closed:
            self._writer.flush()

    def summary(self) -> RunSummary:
        """Channels, counts and time span so far."""
        start = self._start_ns if self._start_ns is not None else 0
        return RunSummary(
            file_name=self.file_name,
            channels=[
                ChannelStats(c.topic, c.msgtype, c.metadata, c.count)
                for c in self._channels.values()
            ],
            start_ns=start,
            end_ns=max(start, self._end_ns),
        )

    def close(self, *, metadata: bool = True) -> RunSummary:
        """Finish the file (summary, footer) and write ``metadata.yaml`` unless told not to.

        A second call does nothing but return the summary.
        """
        summary = self.summary()
        if self._closed:
            return summary
        self._closed = True
        try:
            self._writer.flush()
            text = yaml.safe_dump(
                metadata_dict(summary)["rosbag2_bagfile_information"], sort_keys=False
            )
            self._writer.add_metadata("rosbag2", {"serialized_metadata": text.strip()})
            self._writer.finish()
            self._stream.flush()
            os.fsync(self._stream.fileno())
        finally:
            self._stream.close()
        if metadata:
            write_metadata(self.path.parent, summary)
        return summary

    def abort(self) -> None:
        """Close the file as it is, unfinished (no summary, no footer, no ``metadata.yaml``):
        what a crash leaves behind; :func:`repair` makes it complete."""
        if not self._closed:
            self._closed = True
            self._stream.close()

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"{self.path}: writer is closed")


# --- metadata.yaml ---------------------------------------------------------------------------


def _qos_list(metadata: dict[str, str]) -> list[Any]:
    text = metadata.get("offered_qos_profiles", "")
    if not text.strip():
        return []
    loaded = yaml.safe_load(text)
    return loaded if isinstance(loaded, list) else []


def metadata_dict(summary: RunSummary) -> dict[str, Any]:
    """The rosbag2 (version 9) ``metadata.yaml`` content of a recording."""
    count = summary.message_count
    start = summary.start_ns if count else 0
    duration = summary.end_ns - summary.start_ns if count else 0
    return {
        "rosbag2_bagfile_information": {
            "version": ROSBAG2_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": c.topic,
                        "type": c.msgtype,
                        "serialization_format": MESSAGE_ENCODING,
                        "offered_qos_profiles": _qos_list(c.metadata),
                        "type_description_hash": c.metadata.get("topic_type_hash", ""),
                    },
                    "message_count": c.count,
                }
                for c in summary.channels
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [summary.file_name],
            "files": [
                {
                    "path": summary.file_name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": None,
            "ros_distro": "jazzy",
        }
    }


def write_metadata(run_dir: str | os.PathLike[str], summary: RunSummary) -> Path:
    """Write ``metadata.yaml`` into ``run_dir`` (atomically: a temporary file, renamed)."""
    path = Path(run_dir) / METADATA_YAML
    tmp = path.with_name(f".{METADATA_YAML}.tmp")
    tmp.write_text(yaml.safe_dump(metadata_dict(summary), sort_keys=False), encoding="utf-8")
    os.replace(tmp, path)
    return path
