"""Trusted V2V foundation (issue 10): the run authority's keys, deterministic signatures, and the
receiver's checks, each rejection reason produced by a crafted message and counted."""

from __future__ import annotations

import hashlib
import shutil
from dataclasses import replace
from datetime import timedelta
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from cryptography.hazmat.primitives import hashes
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.hazmat.primitives.asymmetric.utils import decode_dss_signature
from hypothesis import given, settings
from hypothesis import strategies as st

from platoon.errors import SecurityError, UsageError
from platoon.security import (
    COORDINATOR,
    WORLD,
    CertificateSchedule,
    MessageKind,
    Rejection,
    ReplayCache,
    Signed,
    Verifier,
    create_authority,
    hashed_id8,
    load_certificates,
    load_identity,
    load_trust,
    sign,
    vehicle_id_of,
    vehicle_principal,
)
from platoon.security.keys import check_issued, check_principal, utc_now
from platoon.security.signing import P256_ORDER, SIGNATURE_BYTES, canonical_bytes, raw_signature

BEACON = MessageKind.BEACON
NAMES = [vehicle_principal(i) for i in (4, 5)] + [COORDINATOR, WORLD]
T0_S = 100.0  #: a receiver's clock in the tests, s


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    """One run's key directory (and another authority's), made once for the module."""
    root = tmp_path_factory.mktemp("keys")
    run = create_authority(root / "run", NAMES)
    other = create_authority(root / "other", NAMES[:1])
    authority = load_trust(run)
    certificates = list(load_certificates(run).values())
    return SimpleNamespace(
        dir=run,
        other_dir=other,
        authority=authority,
        ids={name: load_identity(run, name) for name in NAMES},
        other=load_identity(other, NAMES[0]),
        garbage_verifier=Verifier(authority, certificates=certificates),  # for hypothesis
        tamper_verifier=Verifier(authority, certificates=certificates),
    )


def verifier(keys: SimpleNamespace, **kwargs: Any) -> Verifier:
    """A receiver that knows every certificate of the run."""
    return Verifier(keys.authority, certificates=load_certificates(keys.dir).values(), **kwargs)


# ---- keys ---------------------------------------------------------------------------------------
def test_the_authority_issues_a_key_and_certificate_to_each_principal(
    keys: SimpleNamespace,
) -> None:
    files = sorted(p.name for p in keys.dir.iterdir())
    assert files == sorted(
        ["authority.pem"] + [f"{n}.key.pem" for n in NAMES] + [f"{n}.cert.pem" for n in NAMES]
    )
    assert b"PRIVATE KEY" not in (keys.dir / "authority.pem").read_bytes()  # certificate only
    for name, identity in keys.ids.items():
        assert (keys.dir / f"{name}.key.pem").stat().st_mode & 0o777 == 0o600
        assert check_issued(identity.certificate, keys.authority) == name == identity.name
        assert identity.digest == hashlib.sha256(identity.certificate_der).digest()[:8]
        assert identity.digest == hashed_id8(identity.certificate)
    assert len({i.digest for i in keys.ids.values()}) == len(NAMES)
    assert "PRIVATE" not in repr(keys.ids[WORLD])
    assert not [p for p in keys.dir.parent.iterdir() if p.name.startswith(".")]  # no staging


def test_a_certificate_from_another_authority_is_refused(
    keys: SimpleNamespace, tmp_path: Path
) -> None:
    with pytest.raises(SecurityError, match="not issued by the run's authority"):
        check_issued(keys.other.certificate, keys.authority)
    mixed = tmp_path / "mixed"
    shutil.copytree(keys.dir, mixed)
    name = NAMES[0]
    for suffix in (".key.pem", ".cert.pem"):
        (mixed / f"{name}{suffix}").unlink()
        shutil.copy2(keys.other_dir / f"{name}{suffix}", mixed / f"{name}{suffix}")
    with pytest.raises(SecurityError, match=f"{name}.cert.pem: .*not issued by the run's"):
        load_identity(mixed, name)
    with pytest.raises(SecurityError, match="not issued"):
        Verifier(keys.authority, certificates=[keys.other.certificate])
    v = Verifier(keys.authority)
    assert v.learn(keys.other.certificate_der) is None
    signed = sign(keys.other, b"x", T0_S, kind=BEACON)
    assert not v.accept(signed, b"x", kind=BEACON, sender=name, now_s=T0_S,
                        certificate=keys.other.certificate_der)  # fmt: skip
    assert v.counts()["bad_certificate"] == 1


def _copy(keys: SimpleNamespace, tmp_path: Path) -> Path:
    out = tmp_path / "copy"
    shutil.copytree(keys.dir, out)
    return out


def test_bad_or_missing_key_files_are_one_clear_error(
    keys: SimpleNamespace, tmp_path: Path
) -> None:
    name = NAMES[0]
    key, cert = f"{name}.key.pem", f"{name}.cert.pem"
    cases: list[tuple[str, Any]] = [
        ("authority.pem: cannot read", lambda d: (d / "authority.pem").unlink()),
        ("authority.pem: not a PEM certificate", lambda d: (d / "authority.pem").write_text("x")),
        (f"{cert}: cannot read", lambda d: (d / cert).unlink()),
        (f"{key}: cannot read", lambda d: (d / key).unlink()),
        ("readable by others (mode 0644); chmod 600", lambda d: (d / key).chmod(0o644)),
        ("not an unencrypted PEM private key", lambda d: (d / key).write_text("x")),
        (f"not the key of {cert}", lambda d: shutil.copy2(d / f"{WORLD}.key.pem", d / key)),
        (f"issued to {WORLD}, not {name}",
         lambda d: shutil.copy2(d / f"{WORLD}.cert.pem", d / cert)),
        ("larger than", lambda d: (d / "authority.pem").write_bytes(b"-" * 100_000)),
    ]  # fmt: skip
    for needle, damage in cases:
        directory = _copy(keys, tmp_path)
        damage(directory)
        with pytest.raises(SecurityError, match=needle.replace("(", r"\(").replace(")", r"\)")):
            load_identity(directory, name)
        shutil.rmtree(directory)
    with pytest.raises(SecurityError, match="cannot read"):
        load_trust(tmp_path / "no" / "such")
    later = utc_now() + timedelta(days=31)
    with pytest.raises(SecurityError, match="not valid now"):
        load_identity(keys.dir, name, now=later)
    with pytest.raises(SecurityError, match="principal '../x'"):
        load_identity(keys.dir, "../x")
    assert issubclass(SecurityError, UsageError)  # a bad key file is bad input: exit 2


def test_principal_names_are_checked_in_one_place() -> None:
    assert vehicle_principal(7) == "vehicle-7" and vehicle_id_of("vehicle-7") == 7
    assert vehicle_id_of(COORDINATOR) is None and vehicle_id_of("vehicle-0") is None
    assert vehicle_id_of("vehicle-4294967296") is None
    for bad in ("vehicle-0", "vehicle-07", "vehicle-x", "Coordinator", "world/..", "", "a b"):
        with pytest.raises(SecurityError):
            check_principal(bad)
    with pytest.raises(SecurityError):
        vehicle_principal(0)


def test_create_authority_refuses_an_existing_directory_and_bad_arguments(tmp_path: Path) -> None:
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("keep")
    with pytest.raises(SecurityError, match="exists and is not an empty directory"):
        create_authority(tmp_path / "full", [WORLD])
    assert (tmp_path / "full" / "x").read_text() == "keep"
    create_authority(tmp_path / "full", [WORLD], replace=True)
    assert sorted(p.name for p in (tmp_path / "full").iterdir())[0] == "authority.pem"
    (tmp_path / "empty").mkdir()
    create_authority(tmp_path / "empty", [WORLD])  # an empty directory is filled
    for principals, validity_s in (([], 1.0), ([WORLD], 0.0), ([WORLD], float("nan"))):
        with pytest.raises(SecurityError):
            create_authority(tmp_path / "bad", principals, validity_s)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "full"]


# ---- signing ------------------------------------------------------------------------------------
def test_signatures_are_deterministic_fixed_size_and_low_s(keys: SimpleNamespace) -> None:
    identity = keys.ids[NAMES[0]]
    first = sign(identity, b"beacon", 1.25, kind=BEACON)
    assert first == sign(identity, b"beacon", 1.25, kind=BEACON)  # RFC 6979
    assert first.signer == identity.digest and first.generation_time_ns == 1_250_000_000
    assert len(first.signature) == SIGNATURE_BYTES
    others = {sign(identity, bytes([i]), 1.25, kind=BEACON).signature for i in range(40)}
    assert len(others) == 40
    for sig in others:
        assert 0 < int.from_bytes(sig[32:], "big") <= P256_ORDER // 2
    assert sign(identity, b"beacon", 1.25, kind=MessageKind.COMMAND) != first


def test_the_signed_bytes_separate_kinds_signers_and_times() -> None:
    a = canonical_bytes(BEACON, b"\x01" * 8, 5, b"c")
    assert a.startswith(b"PLTNSIG1\x01") and a.endswith(b"\x00" * 7 + b"\x05c")
    assert a != canonical_bytes(MessageKind.COMMAND, b"\x01" * 8, 5, b"c")
    assert a != canonical_bytes(BEACON, b"\x02" * 8, 5, b"c")
    assert a != canonical_bytes(BEACON, b"\x01" * 8, 6, b"c")


def test_a_high_s_twin_of_a_genuine_signature_is_refused(keys: SimpleNamespace) -> None:
    """(r, n - s) is valid ECDSA too: refused, or it would slip past the replay cache."""
    identity = keys.ids[NAMES[0]]
    signed = sign(identity, b"x", T0_S, kind=BEACON)
    r, s = (
        int.from_bytes(signed.signature[:32], "big"),
        int.from_bytes(signed.signature[32:], "big"),
    )
    twin = replace(signed, signature=r.to_bytes(32, "big") + (P256_ORDER - s).to_bytes(32, "big"))
    v = verifier(keys)
    assert v.check(twin, b"x", kind=BEACON, sender=identity.name, now_s=T0_S) == "bad_signature"
    assert v.accept(signed, b"x", kind=BEACON, sender=identity.name, now_s=T0_S)
    for i in range(20):  # randomised DER signatures, about half of them high-s, made low
        der = identity.private_key.sign(b"%d" % i, ec.ECDSA(hashes.SHA256()))
        r, s = decode_dss_signature(der)
        assert raw_signature(der) == r.to_bytes(32, "big") + min(s, P256_ORDER - s).to_bytes(
            32, "big"
        )


def test_the_certificate_schedule_is_once_a_second_or_on_request() -> None:
    schedule = CertificateSchedule(1.0)
    due = [schedule.due(t / 10) for t in range(25)]
    assert [t for t, d in enumerate(due) if d] == [0, 10, 20]
    schedule.request()
    assert schedule.due(2.5) and not schedule.due(2.6)


# ---- verification: one crafted message per reason -----------------------------------------------
def test_each_rejection_reason_is_produced_and_counted(keys: SimpleNamespace) -> None:
    v4, v5 = keys.ids[vehicle_principal(4)], keys.ids[vehicle_principal(5)]
    v = Verifier(keys.authority)  # knows no certificate yet
    content = b"beacon of vehicle 4"

    def check(signed: Signed | None, sender: str = v4.name, now_s: float = T0_S, **kw: Any) -> Any:
        return v.check(signed, content, kind=kw.pop("kind", BEACON), sender=sender, now_s=now_s,
                       **kw)  # fmt: skip

    good = sign(v4, content, T0_S, kind=BEACON)
    assert check(None) == "unsigned"
    assert check(Signed(bytes(8), 0, bytes(64))) == "unsigned"  # a message's default fields
    assert check(replace(good, signature=good.signature[:63])) == "malformed"
    assert check(replace(good, signer=good.signer + b"\x00")) == "malformed"
    assert check(replace(good, generation_time_ns=1.0e11)) == "malformed"  # type: ignore[arg-type]
    assert check(replace(good, generation_time_ns=2**63)) == "malformed"
    assert check(good, certificate=b"garbage") == "bad_certificate"
    assert check(good, certificate=v5.certificate_der) == "bad_certificate"  # not the signer's
    assert check(good) == "unknown_signer"
    assert check(good, certificate=v4.certificate_der) is None  # learned, and accepted
    assert check(good) == "replay"
    flipped = bytes([good.signature[0] ^ 1]) + good.signature[1:]
    assert check(replace(good, signature=flipped)) == "bad_signature"
    other = sign(v4, content, T0_S + 0.001, kind=BEACON)
    assert check(other, kind=MessageKind.COMMAND) == "bad_signature"  # a beacon is no command
    forged = sign(v4, b"beacon of vehicle 5", T0_S, kind=BEACON)
    assert v.check(forged, b"beacon of vehicle 5", kind=BEACON, sender=v5.name, now_s=T0_S,
                   certificate=v4.certificate_der) == "wrong_signer"  # fmt: skip
    command = sign(v4, content, T0_S, kind=MessageKind.COMMAND)  # a vehicle's key, a command
    assert check(command, sender=COORDINATOR, kind=MessageKind.COMMAND) == "wrong_signer"
    assert check(sign(v4, content, T0_S + 0.041, kind=BEACON)) == "future"
    assert check(sign(v4, content, T0_S + 0.040, kind=BEACON)) is None  # the limit itself
    assert check(sign(v4, content, T0_S - 2.001, kind=BEACON)) == "stale"
    assert check(sign(v4, content, T0_S - 2.0, kind=BEACON)) is None
    assert check(sign(v4, content, T0_S + 0.01, kind=BEACON), budget=lambda: False) == (
        "rate_limited"  # every cheap check passed, but no budget for the signature check
    )
    assert v.counts() == {
        "unsigned": 2,
        "malformed": 4,
        "bad_certificate": 2,
        "unknown_signer": 1,
        "wrong_signer": 2,
        "future": 1,
        "stale": 1,
        "replay": 1,
        "rate_limited": 1,
        "bad_signature": 2,
    }
    assert list(v.counts()) == [r.value for r in Rejection]  # every reason, in check order
    assert v.accepted == 3 and v.rejected == 17


def test_a_latched_message_that_arrives_late_is_accepted_and_an_older_one_refused(
    keys: SimpleNamespace,
) -> None:
    """A CAV's parameters are published once at start and re-delivered to whoever discovers
    the topic later, after that CAV's beacons have flowed for seconds: neither its age nor the
    beacons' replay floor refuse it (the failure that kept a CAV out of a real-time run); a
    re-delivery is accepted, an older copy is a replay."""
    v4 = keys.ids[vehicle_principal(4)]
    v = verifier(keys)
    params = MessageKind.VEHICLE_PARAMS

    def check(signed: Signed, content: bytes, now_s: float, **kw: Any) -> Any:
        return v.check(signed, content, kind=kw.pop("kind", BEACON), sender=v4.name,
                       now_s=now_s, **kw)  # fmt: skip

    first = sign(v4, b"params", T0_S, kind=params)
    for i in range(1, 60):  # 6 s of beacons: the replay floor passes T0_S
        now = T0_S + 0.1 * i
        assert check(sign(v4, b"b%d" % i, now, kind=BEACON), b"b%d" % i, now) is None
    assert check(sign(v4, b"late", T0_S, kind=BEACON), b"late", T0_S + 6) == "stale"
    assert check(first, b"params", T0_S + 6, kind=params, latched=True) is None
    assert check(first, b"params", T0_S + 7, kind=params, latched=True) is None  # re-delivered
    newer = sign(v4, b"params2", T0_S + 3, kind=params)
    assert check(newer, b"params2", T0_S + 7, kind=params, latched=True) is None
    assert check(first, b"params", T0_S + 8, kind=params, latched=True) == "replay"
    assert check(newer, b"forged", T0_S + 8, kind=params, latched=True) == "bad_signature"
    assert check(newer, b"params2", T0_S + 8, kind=BEACON, latched=True) == "bad_signature"


def test_the_windows_are_parameters(keys: SimpleNamespace) -> None:
    identity = keys.ids[WORLD]
    v = verifier(keys, max_future_s=0.0, max_age_s=300.0)  # e.g. +-5 min for other messages
    late = sign(identity, b"s", T0_S - 299.0, kind=MessageKind.SENSING)
    ahead = sign(identity, b"s", T0_S + 0.001, kind=MessageKind.SENSING)
    assert v.accept(late, b"s", kind=MessageKind.SENSING, sender=WORLD, now_s=T0_S)
    assert v.check(ahead, b"s", kind=MessageKind.SENSING, sender=WORLD, now_s=T0_S) == "future"
    with pytest.raises(ValueError, match="max_age_s"):
        verifier(keys, max_age_s=float("inf"))
    with pytest.raises(ValueError, match="now_s"):
        v.check(late, b"s", kind=MessageKind.SENSING, sender=WORLD, now_s=float("nan"))


def test_message_fields_as_ros_gives_them_are_read(keys: SimpleNamespace) -> None:
    """uint8[8] and uint8[64] fields arrive as numpy arrays or lists, int64 as numpy ints."""
    identity = keys.ids[NAMES[0]]
    signed = sign(identity, b"c", T0_S, kind=BEACON)
    as_numpy = Signed(
        np.frombuffer(signed.signer, np.uint8),  # type: ignore[arg-type]
        np.int64(signed.generation_time_ns),  # type: ignore[arg-type]
        list(signed.signature),  # type: ignore[arg-type]
    )
    v = verifier(keys)
    cert = np.frombuffer(identity.certificate_der, np.uint8)
    assert v.accept(
        as_numpy, b"c", kind=BEACON, sender=identity.name, now_s=T0_S, certificate=cert
    )


GARBAGE = (
    st.none()
    | st.binary(max_size=80)
    | st.integers()
    | st.floats()
    | st.text(max_size=10)
    | st.lists(st.integers(-300, 300), max_size=70)
    | st.booleans()
)


@settings(max_examples=300, deadline=None)
@given(signer=GARBAGE, time_ns=GARBAGE, signature=GARBAGE, content=GARBAGE, certificate=GARBAGE)
def test_garbage_is_counted_never_raised(
    keys: SimpleNamespace,
    signer: Any,
    time_ns: Any,
    signature: Any,
    content: Any,
    certificate: Any,
) -> None:
    v = keys.garbage_verifier
    before = v.rejected + v.accepted
    reason = v.check(Signed(signer, time_ns, signature), content, kind=BEACON, sender=WORLD,
                     now_s=T0_S, certificate=certificate)  # fmt: skip
    assert reason is not None and v.rejected == before + 1
    assert v.check(signer, content, kind=BEACON, sender=WORLD, now_s=T0_S) is not None


# ---- any single-byte change is refused ----------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(
    field=st.sampled_from(["content", "signature", "generation_time"]),
    index=st.integers(0, 63),
    xor=st.integers(1, 255),
)
def test_any_single_byte_change_is_refused(
    keys: SimpleNamespace, field: str, index: int, xor: int
) -> None:
    identity, v = keys.ids[WORLD], keys.tamper_verifier
    content = bytes(range(48))
    signed = sign(identity, content, T0_S, kind=BEACON)
    before = v.counts()["bad_signature"]
    if field == "content":
        data = bytearray(content)
        data[index % len(data)] ^= xor
        content = bytes(data)
    elif field == "signature":
        sig = bytearray(signed.signature)
        sig[index] ^= xor
        signed = replace(signed, signature=bytes(sig))
    else:
        raw = bytearray(signed.generation_time_ns.to_bytes(8, "big", signed=True))
        raw[index % 8] ^= xor
        signed = replace(signed, generation_time_ns=int.from_bytes(raw, "big", signed=True))
    reason = v.check(signed, content, kind=BEACON, sender=identity.name, now_s=T0_S)
    if field == "generation_time":  # a time moved out of the window is refused before
        assert reason in ("bad_signature", "future", "stale")
    else:
        assert reason == "bad_signature"
        assert v.counts()["bad_signature"] == before + 1
    assert v.accepted == 0


# ---- the replay cache ---------------------------------------------------------------------------
def test_the_replay_cache_stays_bounded_and_refuses_every_copy() -> None:
    """50,000 distinct messages from one signer, 10,000 per second of clock, into a cache of at
    most 1,000: never more than 1,000 entries, and no copy of any of them accepted."""
    cache = ReplayCache(window_ns=2_000_000_000, max_entries=1000)
    step_ns = 100_000  # 10 kHz of generation times
    sizes = []
    for i in range(50_000):
        t_ns = i * step_ns
        assert not cache.seen_or_add(t_ns, i.to_bytes(64, "big"), now_ns=t_ns)
        if i % 997 == 0:
            assert cache.seen_or_add(t_ns, i.to_bytes(64, "big"), now_ns=t_ns)  # at once
            j = i // 2  # and an old one, long evicted
            assert cache.seen_or_add(j * step_ns, j.to_bytes(64, "big"), now_ns=t_ns)
        sizes.append(len(cache))
    assert max(sizes) == 1000 and len(cache._heap) == len(cache)
    assert cache.floor_ns == (50_000 - 1001) * step_ns  # the capacity floor


def test_the_replay_cache_evicts_by_age_at_a_normal_rate() -> None:
    """10 Hz for 10 minutes: the window holds 2.0 s x 10 Hz + 1 = 21 entries."""
    cache = ReplayCache(window_ns=2_000_000_000, max_entries=1000)
    for i in range(6000):
        t_ns = i * 100_000_000
        assert not cache.seen_or_add(t_ns, i.to_bytes(64, "big"), now_ns=t_ns + 10_000_000)
        assert len(cache) <= 21
    assert cache.floor_ns < 5999 * 100_000_000 - 2_000_000_000 + 10_000_000


def test_a_verifier_keeps_its_replay_caches_bounded(keys: SimpleNamespace) -> None:
    identity = keys.ids[vehicle_principal(5)]
    v = verifier(keys, max_replay_entries_per_signer=200)
    for i in range(500):  # 50 Hz for 10 s of clock
        t_s = T0_S + i * 0.02
        signed = sign(identity, b"%d" % i, t_s, kind=BEACON)
        assert v.accept(signed, b"%d" % i, kind=BEACON, sender=identity.name, now_s=t_s)
        assert v.replay_entries() <= 2.0 / 0.02 + 1
        assert not v.accept(signed, b"%d" % i, kind=BEACON, sender=identity.name, now_s=t_s)
    assert v.accepted == 500 and v.counts()["replay"] == 500
