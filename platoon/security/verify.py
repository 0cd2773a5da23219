"""Verification at one receiver: is a signed message from whom it claims, fresh, and new?

A `Verifier` holds the run authority's certificate and the certificates it has learned (from
messages that carry one, each accepted only if the authority issued it), and checks a message
in the order of `Rejection`, stopping at the first failure, which it counts. Freshness follows
C2C-CC Basic System Profile RS_BSP_168 for CAMs: a generation time at most 40 ms ahead of the
receiver's clock and at most 2 s behind it; a replay cache refuses a second copy within that
window. A rejection never raises, whatever the message holds; `counts()` is the mapping
reason -> count for summary.json (`v2v.rejected`).
"""

from __future__ import annotations

import heapq
import math
import operator
from collections.abc import Callable, Iterable
from datetime import datetime
from enum import StrEnum
from typing import Final, SupportsIndex, cast

from cryptography import x509
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import ec

from platoon.comms.freshness import MAX_AGE_S, MAX_FUTURE_S
from platoon.errors import SecurityError
from platoon.security.keys import (
    DIGEST_BYTES,
    check_authority,
    check_issued,
    digest_of_der,
    utc_now,
)
from platoon.security.signing import SIGNATURE_BYTES, MessageKind, Signed, signature_valid

MAX_REPLAY_ENTRIES_PER_SIGNER: Final = 1024  #: 500 messages/s of one signer over 2.04 s
MAX_CERTIFICATE_BYTES: Final = 4096  #: ours are about 500 bytes


class Rejection(StrEnum):
    """Why a message is refused, in the order the checks run (the values go to summary.json):
    every cheap check first, so that a flood costs a receiver dictionary lookups, and only a
    message that could be genuine spends the `budget` of signature checks (ECDSA, ~0.1 ms)."""

    UNSIGNED = "unsigned"  #: no signature at all (None, empty or all zero)
    MALFORMED = "malformed"  #: a field of the wrong type or length, a time out of range
    BAD_CERTIFICATE = "bad_certificate"  #: the certificate it carries is not the authority's,
    #: not valid now, unreadable, or not the signer's (its HashedId8 differs)
    UNKNOWN_SIGNER = "unknown_signer"  #: no certificate known for the signer's HashedId8
    WRONG_SIGNER = "wrong_signer"  #: the signer's certificate is another principal's than claimed
    FUTURE = "future"  #: generated more than max_future_s ahead of the receiver's clock
    STALE = "stale"  #: generated more than max_age_s before the receiver's clock
    REPLAY = "replay"  #: a copy of a message accepted within the window
    RATE_LIMITED = "rate_limited"  #: past the cheap checks, but over the receiver's budget of
    #: signature checks for this stream (a flood): refused unverified
    BAD_SIGNATURE = "bad_signature"  #: the signature does not verify (or is not low-s)


def _as_bytes(value: object) -> bytes | None:
    """Bytes from a bytes-like value or a sequence of ints 0..255 (a uint8[] message field);
    None for anything else (an int would give that many zero bytes: refused)."""
    if isinstance(value, bytes):
        return value
    if isinstance(value, bytearray | memoryview):
        return bytes(value)
    if isinstance(value, str) or not isinstance(value, Iterable):
        return None
    try:
        return bytes(cast("Iterable[SupportsIndex]", value))
    except (TypeError, ValueError, OverflowError, BufferError):
        return None


class ReplayCache:
    """The (generation time, signature) pairs of one signer's accepted messages, to refuse a
    second copy, in memory bounded by `max_entries` however many messages arrive.

    Entries are evicted once older than the window, or the oldest first when more than
    `max_entries` remain; either way a floor rises to the evicted generation time, and a
    message generated at or before the floor is refused as if it were a copy.

    Why this never accepts a copy: (1) every cached entry is above the floor (eviction removes
    all entries at or below it each time it rises); (2) the floor never falls. A message accepted
    at generation time g is cached; when a copy arrives, either its entry is still cached (a
    copy), or it was evicted, which only happens once the floor reached g (or beyond), so the
    copy is at or below the floor (refused).
    Why memory stays bounded: after every `seen_or_add` the cache holds at most `max_entries`
    entries (the loop evicts down to that); each is one heap item and one set member. Within
    that, it holds only messages generated within (floor, clock + max_future_s], which at a
    signer's rate R of accepted messages is at most R x (max_age_s + max_future_s) entries.
    """

    def __init__(self, window_ns: int, max_entries: int) -> None:
        if window_ns < 0 or max_entries < 1:
            raise ValueError(
                f"need window_ns >= 0 and max_entries >= 1, got {window_ns}, {max_entries}"
            )
        self.window_ns = window_ns
        self.max_entries = max_entries
        self._keys: set[bytes] = set()
        self._heap: list[tuple[int, bytes]] = []
        self._floor_ns = -(2**63)  #: messages generated at or before this are refused
        self._horizon_ns = -(2**63)  #: the latest receiver clock seen

    def __len__(self) -> int:
        return len(self._keys)

    @property
    def floor_ns(self) -> int:
        """Messages generated at or before this time are refused, ns."""
        return self._floor_ns

    def _raise_floor(self, floor_ns: int) -> None:
        self._floor_ns = max(self._floor_ns, floor_ns)
        while self._heap and self._heap[0][0] <= self._floor_ns:
            _, key = heapq.heappop(self._heap)
            self._keys.discard(key)

    def seen(self, generation_time_ns: int, signature: bytes) -> bool:
        """Whether `seen_or_add` would refuse it now (no change to the cache)."""
        key = generation_time_ns.to_bytes(8, "big", signed=True) + signature
        return generation_time_ns <= self._floor_ns or key in self._keys

    def seen_or_add(self, generation_time_ns: int, signature: bytes, now_ns: int) -> bool:
        """True (refuse) for a copy or a message at or below the floor; else remember it."""
        self._horizon_ns = max(self._horizon_ns, now_ns)
        self._raise_floor(self._horizon_ns - self.window_ns - 1)
        key = generation_time_ns.to_bytes(8, "big", signed=True) + signature
        if generation_time_ns <= self._floor_ns or key in self._keys:
            return True
        self._keys.add(key)
        heapq.heappush(self._heap, (generation_time_ns, key))
        if len(self._heap) > self.max_entries:
            self._raise_floor(self._heap[0][0])
        return False


class _Signer:
    """A learned certificate: whose it is, its key, that signer's replay cache, and the time of
    its latest latched message of each kind."""

    __slots__ = ("key", "latched_ns", "principal", "replays")

    def __init__(self, principal: str, key: ec.EllipticCurvePublicKey, replays: ReplayCache):
        self.principal = principal
        self.key = key
        self.replays = replays
        self.latched_ns: dict[MessageKind, int] = {}  #: latest latched generation time by kind


class Verifier:
    """The checks at one receiver, with the certificates it knows and a count per reason.

    Memory is bounded: one entry per certificate the authority issued (nobody else can add one),
    each with a `ReplayCache` of at most `max_replay_entries_per_signer` entries.
    """

    def __init__(
        self,
        authority: x509.Certificate,
        *,
        max_future_s: float = MAX_FUTURE_S,
        max_age_s: float = MAX_AGE_S,
        max_replay_entries_per_signer: int = MAX_REPLAY_ENTRIES_PER_SIGNER,
        certificates: Iterable[x509.Certificate] = (),
        wall_clock: Callable[[], datetime] = utc_now,
    ) -> None:
        """`certificates` are known from the start (each must be the authority's, else a
        `SecurityError`); `wall_clock` is what certificate validity is checked against."""
        for name, value in (("max_future_s", max_future_s), ("max_age_s", max_age_s)):
            if not (math.isfinite(value) and 0 <= value <= 3600):
                raise ValueError(f"{name} must be in 0..3600 s, got {value!r}")
        check_authority(authority, now=wall_clock())
        self.authority = authority
        self.max_future_ns = round(max_future_s * 1e9)
        self.max_age_ns = round(max_age_s * 1e9)
        self._max_replays = max_replay_entries_per_signer
        self._wall_clock = wall_clock
        self._signers: dict[bytes, _Signer] = {}
        self._counts = dict.fromkeys(Rejection, 0)
        self.accepted = 0  #: messages accepted so far
        for certificate in certificates:
            self._learn(certificate)

    # ---- certificates ----------------------------------------------------------------------
    def _learn(self, certificate: x509.Certificate) -> bytes:
        """Add an issued certificate (its HashedId8 returned); `SecurityError` if not issued."""
        principal = check_issued(certificate, self.authority, now=self._wall_clock())
        digest = digest_of_der(certificate.public_bytes(serialization.Encoding.DER))
        if digest not in self._signers:
            key = certificate.public_key()
            assert isinstance(key, ec.EllipticCurvePublicKey)  # check_issued made sure
            replays = ReplayCache(self.max_age_ns, self._max_replays)
            self._signers[digest] = _Signer(principal, key, replays)
        return digest

    def learn(self, certificate_der: object) -> bytes | None:
        """Learn a certificate carried in a message (DER); its HashedId8, or None if it is not
        one the authority issued and valid now. Never raises."""
        der = _as_bytes(certificate_der)
        if der is None or not 0 < len(der) <= MAX_CERTIFICATE_BYTES:
            return None
        digest = digest_of_der(der)
        if digest in self._signers:  # known: no need to parse or check it again
            return digest
        try:
            return self._learn(x509.load_der_x509_certificate(der))
        except (SecurityError, ValueError, TypeError):
            return None

    def knows(self, digest: bytes) -> bool:
        """Whether a certificate with this HashedId8 is known (else ask the sender for it)."""
        return digest in self._signers

    # ---- messages --------------------------------------------------------------------------
    def check(
        self,
        signed: Signed | None,
        content: bytes,
        *,
        kind: MessageKind,
        sender: str,
        now_s: float,
        certificate: object = None,
        budget: Callable[[], bool] | None = None,
        latched: bool = False,
    ) -> Rejection | None:
        """Why the message is refused (counted), or None if accepted (counted too).

        `sender` is the principal the message claims to come from (`vehicle_principal(id)` for a
        beacon's vehicle id; `COORDINATOR` for a command), `now_s` the receiver's clock on the
        same time base as the generation times, `certificate` the DER one the message carries,
        if any. `budget`, if given, is asked (and spent) right before each expensive check (a
        signature, a new certificate); False refuses the message as `rate_limited`. A
        non-finite `now_s` is the receiver's bug: a `ValueError`.

        A `latched` message (sent once, re-delivered to late joiners: a vehicle's parameters) is
        checked for who signed it, not for its age, and against its own replay rule: refused
        only if older than the latest latched message of its kind from that signer. Its
        re-delivery is accepted (it says the same again), and it never meets the age-based
        replay cache, whose floor has long passed it when it arrives after the signer's beacons.
        """
        if not math.isfinite(now_s):
            raise ValueError(f"now_s must be finite, got {now_s!r}")
        reason = self._reason(signed, content, MessageKind(kind), sender, round(now_s * 1e9),
                              certificate, budget, latched)  # fmt: skip
        if reason is None:
            self.accepted += 1
        else:
            self._counts[reason] += 1
        return reason

    def accept(
        self,
        signed: Signed | None,
        content: bytes,
        *,
        kind: MessageKind,
        sender: str,
        now_s: float,
        certificate: object = None,
    ) -> bool:
        """Whether the message is accepted (see `check`)."""
        return (
            self.check(
                signed, content, kind=kind, sender=sender, now_s=now_s, certificate=certificate
            )
            is None
        )

    def _reason(
        self,
        signed: Signed | None,
        content: object,
        kind: MessageKind,
        sender: str,
        now_ns: int,
        certificate: object,
        budget: Callable[[], bool] | None = None,
        latched: bool = False,
    ) -> Rejection | None:
        if signed is None:
            return Rejection.UNSIGNED
        signature = _as_bytes(getattr(signed, "signature", None))
        if signature is not None and not any(signature):
            return Rejection.UNSIGNED
        signer = _as_bytes(getattr(signed, "signer", None))
        data = _as_bytes(content)
        time_ns = _as_int64(getattr(signed, "generation_time_ns", None))
        if (
            signature is None
            or len(signature) != SIGNATURE_BYTES
            or signer is None
            or len(signer) != DIGEST_BYTES
            or data is None
            or time_ns is None
        ):
            return Rejection.MALFORMED
        if certificate is not None:
            der = _as_bytes(certificate)
            new = der is not None and digest_of_der(der) not in self._signers
            if new and budget is not None and not budget():
                return Rejection.RATE_LIMITED
            if self.learn(certificate) != signer:
                return Rejection.BAD_CERTIFICATE
        known = self._signers.get(signer)
        if known is None:
            return Rejection.UNKNOWN_SIGNER
        if known.principal != sender:
            return Rejection.WRONG_SIGNER
        if latched:
            return self._latched_reason(known, signed, time_ns, signature, data, kind, budget)
        if time_ns - now_ns > self.max_future_ns:
            return Rejection.FUTURE
        if now_ns - time_ns > self.max_age_ns:
            return Rejection.STALE
        if known.replays.seen(time_ns, signature):
            return Rejection.REPLAY
        if budget is not None and not budget():
            return Rejection.RATE_LIMITED
        if not signature_valid(known.key, Signed(signer, time_ns, signature), data, kind=kind):
            return Rejection.BAD_SIGNATURE
        if known.replays.seen_or_add(time_ns, signature, now_ns):
            return Rejection.REPLAY
        return None

    def _latched_reason(
        self,
        known: _Signer,
        signed: Signed,
        time_ns: int,
        signature: bytes,
        data: bytes,
        kind: MessageKind,
        budget: Callable[[], bool] | None,
    ) -> Rejection | None:
        """The checks of a latched message after its signer's (see `check`)."""
        if time_ns < known.latched_ns.get(kind, -(2**63)):
            return Rejection.REPLAY
        if budget is not None and not budget():
            return Rejection.RATE_LIMITED
        genuine = Signed(signed.signer, time_ns, signature)
        if not signature_valid(known.key, genuine, data, kind=kind):
            return Rejection.BAD_SIGNATURE
        known.latched_ns[kind] = time_ns
        return None

    # ---- counts ----------------------------------------------------------------------------
    def counts(self) -> dict[str, int]:
        """Rejected messages by reason (every reason, zeros included), for summary.json."""
        return {reason.value: n for reason, n in self._counts.items()}

    @property
    def rejected(self) -> int:
        """Messages rejected so far, for any reason."""
        return sum(self._counts.values())

    def replay_entries(self) -> int:
        """Entries in all replay caches (bounded: see `ReplayCache`)."""
        return sum(len(s.replays) for s in self._signers.values())


def _as_int64(value: object) -> int | None:
    """An int64 from an integer (Python or numpy), None for anything else (a float, a bool)."""
    if isinstance(value, bool) or not isinstance(value, SupportsIndex):
        return None
    number = operator.index(value)
    return number if -(2**63) <= number < 2**63 else None
