"""Reading a run's recording: ``run.mcap``, finished or cut short.

:class:`RunReader` reads a finished file through its index and an unfinished one (no footer:
its writer died) by a streaming scan, :func:`iter_unfinished`, up to its last complete chunk.
The format as a whole: :mod:`tools.runfile`.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Final

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk

from platoon.errors import RecordingError

RUN_MCAP: Final = "run.mcap"
"""File name of the recording inside a run directory."""

_MAGIC: Final = b"\x89MCAP0\r\n"
_RECORD_HEAD: Final = struct.Struct("<BQ")
_RECORD_NAMES: Final = {Opcode.CHUNK: "chunk", Opcode.HEADER: "header"}


def run_mcap_path(run: str | os.PathLike[str]) -> Path:
    """``run.mcap`` of a run directory, or ``run`` itself if it is an ``.mcap`` file."""
    path = Path(run)
    if path.is_dir():
        return path / RUN_MCAP
    return path


def iter_unfinished(path: str | os.PathLike[str]) -> Iterator[Schema | Channel | Message]:
    """Schemas, channels and messages of an MCAP file in file order, up to where it breaks off.

    For a file whose writer died: every complete record is read (a chunk is checked against
    its CRC); the first truncated or damaged record ends the iteration without an error. A
    finished file reads up to its data end.
    """
    yield from _scan(path, [])


def _scan(path: str | os.PathLike[str], cut: list[str]) -> Iterator[Schema | Channel | Message]:
    """:func:`iter_unfinished`, appending to `cut` how the file ends if it ends early."""
    with Path(path).open("rb") as f:
        size = os.fstat(f.fileno()).st_size
        magic = f.read(len(_MAGIC))
        if magic != _MAGIC:
            if not _MAGIC.startswith(magic):
                raise RecordingError(f"{path}: not an MCAP file (bad magic)")
            cut.append("is empty" if not magic else "ends inside its magic bytes")
            return
        pos, last = len(_MAGIC), "magic bytes"
        while True:
            if pos + _RECORD_HEAD.size > size:
                cut.append(f"ends after its {last}" if pos == size else "ends mid-record")
                return
            opcode, length = _RECORD_HEAD.unpack(f.read(_RECORD_HEAD.size))
            name = _RECORD_NAMES.get(opcode, "record")
            if length > size - pos - _RECORD_HEAD.size:
                cut.append(f"ends mid-{name}")
                return
            body = f.read(length)
            if opcode == Opcode.DATA_END or opcode == Opcode.FOOTER:
                return
            try:
                records = _parse(opcode, body)
            except (McapError, struct.error, ValueError, UnicodeDecodeError, zlib.error):
                cut.append(f"has a damaged {name} at byte {pos}")
                return
            pos += _RECORD_HEAD.size + length
            last = "header" if opcode == Opcode.HEADER else f"last complete {name}"
            yield from records


def _parse(opcode: int, body: bytes) -> list[Schema | Channel | Message]:
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.SCHEMA:
        return [Schema.read(stream)]
    if opcode == Opcode.CHANNEL:
        return [Channel.read(stream)]
    if opcode == Opcode.MESSAGE:
        return [Message.read(stream, len(body))]
    if opcode == Opcode.CHUNK:
        chunk = Chunk.read(stream)
        try:
            inner = breakup_chunk(chunk, validate_crc=True)
        except Exception as exc:  # zstd/lz4 errors have no common base class
            raise ValueError(f"damaged chunk: {exc}") from exc
        return [r for r in inner if isinstance(r, Schema | Channel | Message)]
    return []


class RunReader:
    """The channels and messages of a recording (a run directory or an ``.mcap`` file).

    A finished file is read through its index; an unfinished one (no footer) by a streaming
    scan up to its last complete chunk (:attr:`finished` tells which, :attr:`cut` how it ends).
    """

    def __init__(self, run: str | os.PathLike[str]) -> None:
        self.path = run_mcap_path(run)
        if not Path(run).exists():
            raise RecordingError(f"{run}: not found")
        if not self.path.is_file():
            raise RecordingError(f"{run}: no recording ({self.path.name} not found)")
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.message_counts: dict[int, int] = {}
        self.finished = False
        self.cut: str | None = None
        """How an unfinished file ends (``ends mid-chunk``, ``ends after its header``, ...)."""
        try:
            with self.path.open("rb") as f:
                reader = SeekingReader(f)
                summary = reader.get_summary()
                if summary is None or summary.statistics is None:
                    raise McapError("no summary")
                self.schemas = dict(summary.schemas)
                self.channels = dict(summary.channels)
                self.message_counts = dict(summary.statistics.channel_message_counts)
                self.finished = True
        except (McapError, struct.error, ValueError, OSError):
            self._scan()

    def _scan(self) -> None:
        cut: list[str] = []
        try:
            for record in _scan(self.path, cut):
                if isinstance(record, Schema):
                    self.schemas[record.id] = record
                elif isinstance(record, Channel):
                    self.channels[record.id] = record
                    self.message_counts.setdefault(record.id, 0)
                else:
                    self.message_counts[record.channel_id] = (
                        self.message_counts.get(record.channel_id, 0) + 1
                    )
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot read: {exc.strerror or exc}") from None
        self.cut = cut[0] if cut else "has no summary"

    def repair_hint(self) -> str:
        """What is wrong with an unfinished file and how to mend it, one clause (for a note)."""
        killed = " (recorder killed?)" if self.cut and self.cut.startswith("ends") else ""
        return (
            f"{self.path.name} {self.cut}{killed}: run `platoon repair {self.path.parent}` to "
            "finish it"
        )

    @property
    def topics(self) -> dict[str, str]:
        """Message type (``pkg/msg/Type``) of every recorded topic."""
        return {c.topic: self.msgtype(c) for c in self.channels.values()}

    @property
    def message_count(self) -> int:
        """All messages of the recording (that are readable)."""
        return sum(self.message_counts.values())

    def msgtype(self, channel: Channel) -> str:
        """The message type of a channel (its schema's name)."""
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ""

    def messages(self, topics: Collection[str] | None = None) -> Iterator[tuple[Channel, Message]]:
        """Messages in log-time order (for a finished file; else in file order, which the
        recorder writes in log-time order), optionally only of ``topics``."""
        wanted = None if topics is None else set(topics)
        if self.finished:
            with self.path.open("rb") as f:
                reader = SeekingReader(f)
                for _, channel, message in reader.iter_messages(
                    topics=None if wanted is None else sorted(wanted), log_time_order=True
                ):
                    yield channel, message
            return
        channels: dict[int, Channel] = {}
        for record in iter_unfinished(self.path):
            if isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                found = channels.get(record.channel_id)
                if found is not None and (wanted is None or found.topic in wanted):
                    yield found, record
