"""The run authority: a self-signed CA that gives every principal an ECDSA P-256 key and a
certificate, so a receiver can tell who signed a message (IEEE 1609.2 / ETSI TS 103 097).

A key directory, as `create_authority` writes it and a node on another host can be given:

    authority.pem          the authority's certificate (its private key is never written, so
                           nobody can issue a further certificate for the run)
    <name>.cert.pem        a principal's certificate, issued by the authority
    <name>.key.pem         the principal's private key, PKCS8 PEM, mode 0600

Principals are named here only: `vehicle_principal(id)` (`vehicle-<id>`), `COORDINATOR`, `WORLD`.
A certificate is known by its HashedId8, the first 8 bytes of the SHA-256 of its DER encoding
(as 1609.2 and TS 103 097 name certificates). Anything on disk that cannot be used raises
`platoon.errors.SecurityError` (one line; `platoon` exits 2).
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import shutil
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from functools import cached_property
from pathlib import Path
from typing import Final

from cryptography import x509
from cryptography.exceptions import InvalidSignature, UnsupportedAlgorithm
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from platoon.errors import SecurityError

COORDINATOR: Final = "coordinator"  #: the principal that signs commands
WORLD: Final = "world"  #: the principal that signs sensing and formation steps
VEHICLE_PREFIX: Final = "vehicle-"  #: a vehicle's principal is `vehicle-<id>`
VEHICLE_ID_MAX: Final = 2**32 - 1  #: uint32 on the wire, as `tools.cli.VEHICLE_ID_MAX`

AUTHORITY_FILE: Final = "authority.pem"
KEY_SUFFIX: Final = ".key.pem"
CERT_SUFFIX: Final = ".cert.pem"
KEY_FILE_MODE: Final = 0o600

DIGEST_BYTES: Final = 8  #: a HashedId8
DEFAULT_VALIDITY_S: Final = 30 * 86_400.0  #: a run authority's lifetime (wall clock), s
MAX_VALIDITY_S: Final = 10 * 365 * 86_400.0
CLOCK_SKEW_S: Final = 300.0  #: certificates start this long before issue, for hosts behind, s
MAX_FILE_BYTES: Final = 64 * 1024  #: a PEM file larger than this is not one of ours
CURVE: Final = ec.SECP256R1  #: NIST P-256

_PRINCIPAL = re.compile(r"(coordinator|world|vehicle-[1-9][0-9]{0,9})")


def utc_now() -> datetime:
    """The wall clock that certificate validity is checked against (UTC)."""
    return datetime.now(UTC)


# ---- principals --------------------------------------------------------------------------------
def vehicle_principal(vehicle_id: int) -> str:
    """The principal name of a vehicle: `vehicle-<id>`, id in 1..2^32-1."""
    if not 1 <= vehicle_id <= VEHICLE_ID_MAX:
        raise SecurityError(f"vehicle id {vehicle_id}: must be 1..{VEHICLE_ID_MAX}")
    return f"{VEHICLE_PREFIX}{vehicle_id}"


def vehicle_id_of(principal: str) -> int | None:
    """The vehicle id of a `vehicle-<id>` principal; None for any other name."""
    if not (_PRINCIPAL.fullmatch(principal) and principal.startswith(VEHICLE_PREFIX)):
        return None
    vehicle_id = int(principal[len(VEHICLE_PREFIX) :])
    return vehicle_id if vehicle_id <= VEHICLE_ID_MAX else None


def check_principal(name: str) -> str:
    """`name` if it is a principal (so also a safe file name), else a `SecurityError`."""
    if not _PRINCIPAL.fullmatch(name) or (
        name.startswith(VEHICLE_PREFIX) and vehicle_id_of(name) is None
    ):
        raise SecurityError(
            f"principal {name[:40]!r}: must be {COORDINATOR}, {WORLD} or "
            f"{VEHICLE_PREFIX}<1..{VEHICLE_ID_MAX}>"
        )
    return name


def principal_of(certificate: x509.Certificate) -> str | None:
    """The principal a certificate names (its subject CN), None if it names none."""
    names = certificate.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    if len(names) != 1 or not isinstance(names[0].value, str):
        return None
    name = names[0].value
    return (
        name
        if _PRINCIPAL.fullmatch(name)
        and (not name.startswith(VEHICLE_PREFIX) or vehicle_id_of(name) is not None)
        else None
    )


# ---- digests and checks ------------------------------------------------------------------------
def hashed_id8(certificate: x509.Certificate) -> bytes:
    """The certificate's HashedId8: the first 8 bytes of SHA-256 of its DER encoding."""
    return digest_of_der(certificate.public_bytes(serialization.Encoding.DER))


def digest_of_der(certificate_der: bytes) -> bytes:
    """HashedId8 of a DER-encoded certificate (as carried in a message)."""
    return hashlib.sha256(certificate_der).digest()[:DIGEST_BYTES]


def _check_period(certificate: x509.Certificate, now: datetime, what: str) -> None:
    if not certificate.not_valid_before_utc <= now <= certificate.not_valid_after_utc:
        raise SecurityError(
            f"{what}: not valid now ({now:%Y-%m-%d %H:%M:%S} UTC; valid "
            f"{certificate.not_valid_before_utc:%Y-%m-%d %H:%M:%S} to "
            f"{certificate.not_valid_after_utc:%Y-%m-%d %H:%M:%S} UTC)"
        )


def _is_ca(certificate: x509.Certificate) -> bool:
    try:
        return bool(certificate.extensions.get_extension_for_class(x509.BasicConstraints).value.ca)
    except (x509.ExtensionNotFound, ValueError):
        return False


def _check_p256(certificate: x509.Certificate, what: str) -> ec.EllipticCurvePublicKey:
    try:
        key = certificate.public_key()
    except (ValueError, UnsupportedAlgorithm):
        key = None
    if not isinstance(key, ec.EllipticCurvePublicKey) or not isinstance(key.curve, CURVE):
        raise SecurityError(f"{what}: not an ECDSA P-256 key")
    return key


def check_authority(authority: x509.Certificate, *, now: datetime | None = None) -> None:
    """Raise `SecurityError` unless `authority` is a valid self-signed P-256 CA certificate."""
    _check_p256(authority, "authority")
    try:
        authority.verify_directly_issued_by(authority)
    except (ValueError, TypeError, InvalidSignature):
        raise SecurityError("authority: not a self-signed certificate") from None
    if not _is_ca(authority):
        raise SecurityError("authority: not a CA certificate (basic constraints)")
    _check_period(authority, now or utc_now(), "authority")


def check_issued(
    certificate: x509.Certificate, authority: x509.Certificate, *, now: datetime | None = None
) -> str:
    """The principal of a certificate the authority issued and that is valid now; else a
    `SecurityError` (another authority's, expired, a CA, not P-256, naming no principal)."""
    name = principal_of(certificate)
    what = f"certificate {name or '(no principal)'}"
    try:
        certificate.verify_directly_issued_by(authority)
    except (ValueError, TypeError, InvalidSignature):
        raise SecurityError(f"{what}: not issued by the run's authority") from None
    if name is None:
        raise SecurityError(f"{what}: its subject names no principal")
    if _is_ca(certificate):
        raise SecurityError(f"{what}: is a CA certificate, not a principal's")
    _check_p256(certificate, what)
    _check_period(certificate, now or utc_now(), what)
    return name


# ---- issuing -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Identity:
    """A principal's signing identity: its name, private key, certificate and HashedId8."""

    name: str
    private_key: ec.EllipticCurvePrivateKey = field(repr=False)
    certificate: x509.Certificate = field(repr=False)
    digest: bytes

    @cached_property
    def certificate_der(self) -> bytes:
        """The certificate as carried in a message (DER)."""
        return self.certificate.public_bytes(serialization.Encoding.DER)


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _key_usage(*, ca: bool) -> x509.KeyUsage:
    return x509.KeyUsage(
        digital_signature=not ca,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=ca,
        crl_sign=ca,
        encipher_only=False,
        decipher_only=False,
    )


def _certificate(
    subject: x509.Name,
    public_key: ec.EllipticCurvePublicKey,
    issuer: x509.Name,
    issuer_key: ec.EllipticCurvePrivateKey,
    period: tuple[datetime, datetime],
    *,
    ca: bool,
) -> x509.Certificate:
    builder = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(issuer)
        .public_key(public_key)
        .serial_number(x509.random_serial_number())
        .not_valid_before(period[0])
        .not_valid_after(period[1])
        .add_extension(x509.BasicConstraints(ca=ca, path_length=0 if ca else None), True)
        .add_extension(_key_usage(ca=ca), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(public_key), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(issuer_key.public_key()),
            critical=False,
        )
    )
    return builder.sign(issuer_key, hashes.SHA256())


def _pem(certificate: x509.Certificate) -> bytes:
    return certificate.public_bytes(serialization.Encoding.PEM)


def _write(path: Path, data: bytes, mode: int) -> None:
    """Write a new file with `mode` from the start (O_EXCL: never an existing one)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    try:
        os.fchmod(fd, mode)  # whatever the umask
        os.write(fd, data)
    finally:
        os.close(fd)


def _issue_into(directory: Path, principals: list[str], period: tuple[datetime, datetime]) -> None:
    ca_key = ec.generate_private_key(CURVE())
    ca_name = _name(f"platoon run authority {os.urandom(4).hex()}")
    authority = _certificate(ca_name, ca_key.public_key(), ca_name, ca_key, period, ca=True)
    _write(directory / AUTHORITY_FILE, _pem(authority), 0o644)
    for name in principals:
        key = ec.generate_private_key(CURVE())
        cert = _certificate(_name(name), key.public_key(), ca_name, ca_key, period, ca=False)
        key_pem = key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
        _write(directory / f"{name}{KEY_SUFFIX}", key_pem, KEY_FILE_MODE)
        _write(directory / f"{name}{CERT_SUFFIX}", _pem(cert), 0o644)


def create_authority(
    directory: str | Path,
    principals: Iterable[str],
    validity_s: float = DEFAULT_VALIDITY_S,
    *,
    replace: bool = False,
    now: datetime | None = None,
) -> Path:
    """Create a run authority and issue a key and certificate to each principal, in `directory`.

    Everything is written into a hidden sibling directory that is renamed into place at the end,
    so a half-written directory never looks like a good one. An existing non-empty `directory` is
    refused unless `replace`. The authority's private key stays in memory only.
    """
    given = Path(directory)
    names = list(dict.fromkeys(check_principal(p) for p in principals))
    if not names:
        raise SecurityError("no principals to issue keys for")
    if not (math.isfinite(validity_s) and 0 < validity_s <= MAX_VALIDITY_S):
        raise SecurityError(f"validity_s: must be > 0 and <= {MAX_VALIDITY_S:g}, got {validity_s}")
    start = now or utc_now()
    period = (start - timedelta(seconds=CLOCK_SKEW_S), start + timedelta(seconds=validity_s))
    try:
        out = given.resolve()  # so that `.` too has a name and a parent
        if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not replace)):
            raise SecurityError(f"{given}: exists and is not an empty directory")
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    except (OSError, RuntimeError, ValueError) as exc:  # no parent, a symlink loop, a NUL
        raise SecurityError(
            f"{given}: cannot create ({getattr(exc, 'strerror', None) or exc})"
        ) from None
    try:
        _issue_into(staging, names, period)
        _move_into_place(staging, out)
    except OSError as exc:
        raise SecurityError(f"{given}: cannot write ({exc.strerror or exc})") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)  # gone already when all went well
    return given


def _move_into_place(staging: Path, out: Path) -> None:
    """Rename `staging` to `out`; a previous non-empty `out` is moved aside first, then removed."""
    if out.exists() and any(out.iterdir()):
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
        os.rename(out, old / out.name)
        try:
            os.rename(staging, out)
        except OSError:
            os.rename(old / out.name, out)  # put the previous one back
            os.rmdir(old)
            raise
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(staging, out)  # onto an empty directory, or a new name


# ---- loading -----------------------------------------------------------------------------------
def _read(path: Path) -> bytes:
    try:
        with path.open("rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise SecurityError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if len(data) > MAX_FILE_BYTES:
        raise SecurityError(f"{path}: larger than {MAX_FILE_BYTES} bytes, not a key file")
    return data


def _read_certificate(path: Path) -> x509.Certificate:
    try:
        return x509.load_pem_x509_certificate(_read(path))
    except ValueError:
        raise SecurityError(f"{path}: not a PEM certificate") from None


def _in_file(path: Path, exc: SecurityError) -> SecurityError:
    return SecurityError(f"{path}: {exc}")


def load_trust(directory: str | Path, *, now: datetime | None = None) -> x509.Certificate:
    """The run authority's certificate (`authority.pem`), checked: self-signed CA, valid now."""
    path = Path(directory) / AUTHORITY_FILE
    authority = _read_certificate(path)
    try:
        check_authority(authority, now=now)
    except SecurityError as exc:
        raise _in_file(path, exc) from None
    return authority


def load_certificate(
    directory: str | Path, name: str, *, now: datetime | None = None
) -> x509.Certificate:
    """A principal's certificate (`<name>.cert.pem`), checked to be the authority's, for `name`."""
    authority = load_trust(directory, now=now)
    path = Path(directory) / f"{check_principal(name)}{CERT_SUFFIX}"
    certificate = _read_certificate(path)
    try:
        issued_to = check_issued(certificate, authority, now=now)
    except SecurityError as exc:
        raise _in_file(path, exc) from None
    if issued_to != name:
        raise SecurityError(f"{path}: issued to {issued_to}, not {name}")
    return certificate


def load_certificates(
    directory: str | Path, *, now: datetime | None = None
) -> dict[str, x509.Certificate]:
    """Every principal's certificate in the directory, by name, each checked (a receiver on the
    same host can know them all before the first message)."""
    names = sorted(p.name[: -len(CERT_SUFFIX)] for p in Path(directory).glob(f"*{CERT_SUFFIX}"))
    return {name: load_certificate(directory, name, now=now) for name in names}


def load_identity(directory: str | Path, name: str, *, now: datetime | None = None) -> Identity:
    """A principal's key and certificate, checked: the key is private (mode 0600), P-256, and
    the certificate's; the certificate is the authority's, for `name`, valid now."""
    certificate = load_certificate(directory, name, now=now)
    path = Path(directory) / f"{name}{KEY_SUFFIX}"
    data = _read(path)
    try:
        mode = path.stat().st_mode & 0o777
    except OSError as exc:
        raise SecurityError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if mode & 0o077:
        raise SecurityError(f"{path}: readable by others (mode {mode:04o}); chmod 600 it")
    try:
        key = serialization.load_pem_private_key(data, password=None)
    except (ValueError, TypeError, UnsupportedAlgorithm):
        raise SecurityError(f"{path}: not an unencrypted PEM private key") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey) or not isinstance(key.curve, CURVE):
        raise SecurityError(f"{path}: not an ECDSA P-256 key")
    spki = (serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    if key.public_key().public_bytes(*spki) != certificate.public_key().public_bytes(*spki):
        raise SecurityError(f"{path}: not the key of {name}{CERT_SUFFIX}")
    return Identity(name, key, certificate, hashed_id8(certificate))
