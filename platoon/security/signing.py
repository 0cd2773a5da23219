"""Signing a message's content with a principal's key: ECDSA P-256 / SHA-256, deterministic
(RFC 6979) so that a lockstep run signs the same bytes every time it is run with the same keys.

The signed bytes (`canonical_bytes`) separate domains, so a signature made for one kind of message
can never pass as another's, and bind the signer's certificate (as IEEE 1609.2 hashes the
signer's certificate into what it signs):

    b"PLTNSIG1" | kind (1 byte) | signer HashedId8 (8) | generation time (int64 ns, big-endian)
    | content

A signature is the fixed-size raw r || s (2 x 32 bytes, big-endian) with s in the lower half of
the group order: the other twin (r, n - s), equally valid ECDSA, is refused, so nobody without
the key can turn a captured signature into a second valid one that a replay cache keyed on
the signature would not recognise.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Final

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.hazmat.primitives.asymmetric.utils import (
    decode_dss_signature,
    encode_dss_signature,
)

from platoon.security.keys import DIGEST_BYTES, Identity

MAGIC: Final = b"PLTNSIG1"  #: version 1 of the canonical signed bytes
SCALAR_BYTES: Final = 32
SIGNATURE_BYTES: Final = 2 * SCALAR_BYTES  #: raw r || s
#: the order n of the P-256 group (FIPS 186-4 D.1.2.3), for the low-s rule
P256_ORDER: Final = 0xFFFFFFFF00000000FFFFFFFFFFFFFFFFBCE6FAADA7179E84F3B9CAC2FC632551
_HALF_ORDER: Final = P256_ORDER // 2
_INT64 = struct.Struct(">q")
_SIGN: Final = ec.ECDSA(hashes.SHA256(), deterministic_signing=True)
_VERIFY: Final = ec.ECDSA(hashes.SHA256())


class MessageKind(IntEnum):
    """What a signature is for (the domain-separation tag; values are the wire byte)."""

    BEACON = 1  #: a vehicle's V2V state
    COMMAND = 2  #: the coordinator's command to a CAV
    SENSING = 3  #: the world's sensing message to a CAV
    FORMATION_STEP = 4  #: the coordinator's formation step (its decision of a step)
    WORLD_STATE = 5  #: the world's state of the road
    VEHICLE_PARAMS = 6  #: a vehicle's announced parameters (latched)


@dataclass(frozen=True)
class Signed:
    """What a signed message carries besides its content: the signer's HashedId8 (8 bytes),
    the generation time (integer ns, so that the signed bytes round-trip exactly) and the raw
    r || s signature (64 bytes)."""

    signer: bytes
    generation_time_ns: int
    signature: bytes

    @property
    def generation_time_s(self) -> float:
        """The generation time, s."""
        return self.generation_time_ns / 1e9


def to_ns(time_s: float) -> int:
    """A time in s as integer ns (int64); a `ValueError` if not finite or out of range."""
    if not math.isfinite(time_s) or abs(time_s) >= 9.2e9:
        raise ValueError(f"time must be finite and within int64 ns, got {time_s!r} s")
    return round(time_s * 1e9)


def canonical_bytes(
    kind: MessageKind, signer: bytes, generation_time_ns: int, content: bytes
) -> bytes:
    """The bytes that are signed (see the module docstring)."""
    return b"".join((MAGIC, bytes((kind,)), signer, _INT64.pack(generation_time_ns), content))


def raw_signature(der: bytes) -> bytes:
    """A DER ECDSA signature as fixed-size r || s, with s made low (n - s if s > n / 2)."""
    r, s = decode_dss_signature(der)
    if s > _HALF_ORDER:
        s = P256_ORDER - s
    return r.to_bytes(SCALAR_BYTES, "big") + s.to_bytes(SCALAR_BYTES, "big")


def sign(
    identity: Identity, content: bytes, generation_time_s: float, *, kind: MessageKind
) -> Signed:
    """Sign `content` of a message of `kind` generated at `generation_time_s` (deterministic:
    the same identity, content, kind and time give the same signature)."""
    generation_time_ns = to_ns(generation_time_s)
    data = canonical_bytes(MessageKind(kind), identity.digest, generation_time_ns, content)
    der = identity.private_key.sign(data, _SIGN)
    return Signed(identity.digest, generation_time_ns, raw_signature(der))


def signature_valid(
    public_key: ec.EllipticCurvePublicKey, signed: Signed, content: bytes, *, kind: MessageKind
) -> bool:
    """Whether `signed.signature` is the low-s signature of `public_key` over the canonical bytes
    (never raises on a malformed signature: it is just not valid)."""
    sig = signed.signature
    if len(sig) != SIGNATURE_BYTES or len(signed.signer) != DIGEST_BYTES:
        return False
    r = int.from_bytes(sig[:SCALAR_BYTES], "big")
    s = int.from_bytes(sig[SCALAR_BYTES:], "big")
    if not (0 < r < P256_ORDER and 0 < s <= _HALF_ORDER):
        return False
    if not -(2**63) <= signed.generation_time_ns < 2**63:
        return False
    data = canonical_bytes(kind, signed.signer, signed.generation_time_ns, content)
    try:
        public_key.verify(encode_dss_signature(r, s), data, _VERIFY)
    except InvalidSignature:
        return False
    return True


class CertificateSchedule:
    """When a sender attaches its certificate: at most once per `interval_s`, or with the next
    message after a receiver asked (ETSI TS 103 097 v2.1.1 s7.1.1)."""

    def __init__(self, interval_s: float = 1.0) -> None:
        if not (math.isfinite(interval_s) and interval_s > 0):
            raise ValueError(f"interval_s must be finite and > 0, got {interval_s!r}")
        self.interval_s = interval_s
        self._next_s = -math.inf
        self._asked = False

    def request(self) -> None:
        """A receiver does not know our certificate: attach it to the next message."""
        self._asked = True

    def due(self, now_s: float) -> bool:
        """Whether the message sent at `now_s` carries the certificate (and note it if so)."""
        if not (self._asked or now_s >= self._next_s):
            return False
        self._asked = False
        self._next_s = now_s + self.interval_s
        return True
