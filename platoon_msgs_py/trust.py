"""Signed messages on the wire: a node's keys, the canonical bytes of a message, and the checks
at every receiver (`platoon.security` does the cryptography; this puts it in the messages).

    trust = Trust.load(keys_dir, principal)    # None dir: off (signs nothing, accepts all)
    trust.sign(msg, MessageKind.BEACON, t_s)    # fills msg.signature (certificate about 1/s)
    trust.check(msg, MessageKind.BEACON, vehicle_principal(7), now_s)  # None, or why refused

The signed content is every field of the message but `signature`, in `.msg` order, packed
exactly as it arrives (numbers little-endian at their wire width, sequences and strings with a
uint32 length): what the receiver checks is what the sender put on the wire, whatever the
serializer pads. Time bases: lockstep signs at the sim time of the message's step (so a run
signs the same bytes each time with the same keys: RFC 6979); real time at the system clock
(`wall_time_s`), which hosts keep in sync (NTP or PTP), as V2X stations use GNSS time.
"""

from __future__ import annotations

import functools
import operator
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Final, cast

import numpy as np

from platoon.comms.freshness import Freshness
from platoon.security import (
    CertificateSchedule,
    Identity,
    MessageKind,
    Rejection,
    Signed,
    Verifier,
    load_certificates,
    load_identity,
    load_trust,
    sign,
)

#: Wire types -> (struct format, numpy dtype), little-endian.
_SCALARS: Final = {
    "boolean": ("<?", np.bool_),
    "octet": ("<B", np.uint8),
    "uint8": ("<B", np.uint8),
    "int8": ("<b", np.int8),
    "uint16": ("<H", np.uint16),
    "int16": ("<h", np.int16),
    "uint32": ("<I", np.uint32),
    "int32": ("<i", np.int32),
    "uint64": ("<Q", np.uint64),
    "int64": ("<q", np.int64),
    "float": ("<f", np.float32),
    "double": ("<d", np.float64),
}
_LENGTH: Final = struct.Struct("<I")
SIGNATURE_FIELD: Final = "signature"
Packer = Callable[[Any, list[bytes]], None]


def wall_time_s() -> float:
    """The real-time mode's clock for generation times: the system clock, s since the epoch."""
    return time.time()


def _packer(type_text: str) -> Packer:
    """How to append the bytes of one field of wire type `type_text` (rclpy's spelling)."""
    if type_text in _SCALARS:
        fmt = struct.Struct(_SCALARS[type_text][0])
        return lambda value, out: out.append(fmt.pack(value))
    if type_text == "string" or type_text.startswith("string<"):
        return lambda value, out: out.extend((_LENGTH.pack(len(b := str(value).encode())), b))
    if type_text.startswith("sequence<") or type_text.endswith("]"):
        inner = type_text[9:-1] if type_text.startswith("sequence<") else type_text.split("[")[0]
        inner = inner.split(",")[0]  # sequence<uint8, 10>
        if inner in _SCALARS:
            dtype = np.dtype(_SCALARS[inner][1]).newbyteorder("<")

            def pack_array(value: Any, out: list[bytes]) -> None:
                a = np.asarray(value, dtype)
                out.extend((_LENGTH.pack(a.size), a.tobytes()))

            return pack_array
        element = _packer(inner)

        def pack_list(value: Any, out: list[bytes]) -> None:
            out.append(_LENGTH.pack(len(value)))
            for item in value:
                element(item, out)

        return pack_list
    return _nested(type_text)


@functools.cache
def _nested(type_text: str) -> Packer:
    """The packer of a nested message type (`std_msgs/Header`, ...), from its class."""
    return _message_packer(_message_class(type_text), skip=())


def _message_class(type_text: str) -> Any:
    """The rclpy class of a message type named as in `get_fields_and_field_types`."""
    import importlib

    package, _, name = type_text.partition("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def _is_message(type_text: str) -> bool:
    return "/" in type_text and not type_text.startswith("sequence<") and "[" not in type_text


def _fields(cls: Any, skip: tuple[str, ...], prefix: str = "") -> list[tuple[str, str]]:
    """A message's fields in `.msg` order as (dotted path, wire type), nested messages opened
    (`header.stamp.sec`), so that runs of scalars can be packed at once."""
    flat: list[tuple[str, str]] = []
    for name, kind in cls.get_fields_and_field_types().items():
        if name in skip:
            continue
        if _is_message(kind):
            flat.extend(_fields(_message_class(kind), (), f"{prefix}{name}."))
        else:
            flat.append((f"{prefix}{name}", kind))
    return flat


def _field_packer(element: Packer, get: Callable[[Any], Any]) -> Packer:
    return lambda value, out: element(get(value), out)


def _message_packer(cls: Any, skip: tuple[str, ...]) -> Packer:
    """Pack every field but `skip`: each run of consecutive scalars with one `struct` call (the
    same bytes as one call per field: little-endian formats have no padding), the rest (strings,
    sequences) field by field. It runs for every message signed or checked."""
    parts: list[Packer] = []
    run: list[tuple[str, str]] = []

    def close_run() -> None:
        if not run:
            return
        fmt = struct.Struct("<" + "".join(_SCALARS[kind][0][1:] for _, kind in run))
        get = operator.attrgetter(*(path for path, _ in run))
        if len(run) == 1:
            parts.append(lambda value, out: out.append(fmt.pack(get(value))))
        else:
            parts.append(lambda value, out: out.append(fmt.pack(*get(value))))
        run.clear()

    for path, kind in _fields(cls, skip):
        if kind in _SCALARS:
            run.append((path, kind))
            continue
        close_run()
        parts.append(_field_packer(_packer(kind), operator.attrgetter(path)))
    close_run()

    def pack(value: Any, out: list[bytes]) -> None:
        for part in parts:
            part(value, out)

    return pack


@functools.cache
def _content_packer(cls: Any) -> Packer:
    return _message_packer(cls, skip=(SIGNATURE_FIELD,))


def content_bytes(msg: Any) -> bytes:
    """The signed content of an rclpy message: every field but `signature`, exactly."""
    out: list[bytes] = []
    cls: Any = type(msg)
    _content_packer(cls)(msg, out)
    return b"".join(out)


def signed_of(msg: Any) -> tuple[Signed | None, Any]:
    """The message's signature (None when it has none or it is all zero) and the certificate
    it carries (None when empty)."""
    sig = getattr(msg, SIGNATURE_FIELD, None)
    if sig is None:
        return None, None
    try:
        value = bytes(np.asarray(sig.value, np.uint8))
        signer = bytes(np.asarray(sig.signer, np.uint8))
        when = int(sig.generation_time_ns)
        certificate = bytes(np.asarray(sig.certificate, np.uint8))
    except (TypeError, ValueError, OverflowError, AttributeError):
        return Signed(b"", 0, b""), None  # malformed: the verifier says so
    if not any(value) and not any(signer):
        return None, None
    return Signed(signer, when, value), (certificate or None)


class Trust:
    """One node's keys and checks: what it sends is signed, what it receives verified and,
    when refused, counted by reason (`counts()` -> summary.json `v2v.rejected`)."""

    def __init__(
        self,
        identity: Identity | None,
        verifier: Verifier | None,
        *,
        certificate_interval_s: float = 1.0,
    ) -> None:
        self.identity = identity
        self.verifier = verifier
        self._schedule = CertificateSchedule(certificate_interval_s)

    @classmethod
    def load(
        cls,
        directory: str | Path | None,
        principal: str,
        freshness: Freshness | None = None,
    ) -> Trust:
        """The keys of `principal` in `directory` (`platoon keys`), with every certificate found
        there known from the start and the scenario's `freshness` window; `directory` None:
        security off. A `SecurityError` (one line) if the directory is not usable."""
        if directory is None:
            return cls(None, None)
        identity = load_identity(directory, principal)
        window = freshness or Freshness()
        verifier = Verifier(
            load_trust(directory),
            max_future_s=window.max_future_s,
            max_age_s=window.max_age_s,
            certificates=load_certificates(directory).values(),
        )
        return cls(identity, verifier)

    @property
    def enabled(self) -> bool:
        """Whether this node signs and verifies."""
        return self.identity is not None

    def sign(self, msg: Any, kind: MessageKind, generation_time_s: float) -> Any:
        """Sign `msg` in place (and return it); the certificate rides along about once a
        second. With security off it stays unsigned."""
        if self.identity is None:
            return msg
        signed = sign(self.identity, content_bytes(msg), generation_time_s, kind=kind)
        sig = msg.signature
        sig.signer = np.frombuffer(signed.signer, np.uint8)
        sig.generation_time_ns = signed.generation_time_ns
        sig.value = np.frombuffer(signed.signature, np.uint8)
        if self._schedule.due(generation_time_s):
            sig.certificate = self.identity.certificate_der
        else:
            sig.certificate = b""
        return msg

    def check(
        self,
        msg: Any,
        kind: MessageKind,
        sender: str,
        now_s: float,
        *,
        latched: bool = False,
        budget: Callable[[], bool] | None = None,
    ) -> Rejection | None:
        """Why `msg` is refused (counted), or None: accepted (or security off). `sender` is
        the principal the message claims, `now_s` the receiver's clock on the signer's time
        base. A `latched` message (a vehicle's parameters, sent once) is checked for who
        signed it and for being older than the last one, not for its age. `budget` guards the
        signature check (see `Verifier.check`). Never raises on what the message holds."""
        if self.verifier is None:
            return None
        signed, certificate = signed_of(msg)
        content: bytes | None
        try:
            content = content_bytes(msg)
        except (TypeError, ValueError, OverflowError, struct.error, AttributeError):
            content = None  # the verifier counts it malformed
        return self.verifier.check(
            signed,
            cast("bytes", content),
            kind=kind,
            sender=sender,
            now_s=now_s,
            certificate=certificate,
            budget=budget,
            latched=latched,
        )

    def counts(self) -> dict[str, int]:
        """Refusals by reason, the non-zero ones (empty with security off)."""
        if self.verifier is None:
            return {}
        return {why: n for why, n in self.verifier.counts().items() if n}
