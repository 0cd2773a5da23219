"""Trusted V2V without ROS: a run authority's keys, signed messages, and their verification.

    create_authority(dir, principals)      a CA and a P-256 key + certificate per principal
    load_identity(dir, name) -> Identity   a principal's key and certificate, checked
    load_trust(dir) -> Certificate         the authority's certificate, checked
    sign(identity, content, t_s, kind=)    -> Signed (HashedId8, generation time, r || s)
    Verifier(authority).accept(...)        signer, signature, sender, freshness, replay

Why: any process on the DDS domain can speak for any vehicle (issue 10); the nodes sign what
carries authority and count what they refuse (`Verifier.counts()` -> summary.json).
"""

from platoon.comms.freshness import MAX_AGE_S, MAX_FUTURE_S
from platoon.security.keys import (
    COORDINATOR,
    WORLD,
    Identity,
    create_authority,
    hashed_id8,
    load_certificate,
    load_certificates,
    load_identity,
    load_trust,
    principal_of,
    vehicle_id_of,
    vehicle_principal,
)
from platoon.security.signing import CertificateSchedule, MessageKind, Signed, sign
from platoon.security.verify import Rejection, ReplayCache, Verifier

__all__ = [
    "COORDINATOR",
    "MAX_AGE_S",
    "MAX_FUTURE_S",
    "WORLD",
    "CertificateSchedule",
    "Identity",
    "MessageKind",
    "Rejection",
    "ReplayCache",
    "Signed",
    "Verifier",
    "create_authority",
    "hashed_id8",
    "load_certificate",
    "load_certificates",
    "load_identity",
    "load_trust",
    "principal_of",
    "sign",
    "vehicle_id_of",
    "vehicle_principal",
]
