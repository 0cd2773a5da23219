"""Benchmark: the cost of signing and of verifying one V2V message, in microseconds.

Run: ./dev exec python bench/security_speed.py [--messages 2000] [--content-bytes 200]
One vehicle's identity signs `--messages` distinct beacons (ECDSA P-256 / SHA-256, RFC 6979);
a receiver that knows the certificate verifies each (every check of `Verifier.check`, replay
cache included); learning a carried certificate (its check against the authority) is timed too.
Medians of several rounds, so a busy shared machine skews them less.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from platoon.security import (
    MessageKind,
    Verifier,
    create_authority,
    load_identity,
    load_trust,
    sign,
    vehicle_principal,
)

ROUNDS = 5


def measure(messages: int, content_bytes: int) -> dict[str, float]:
    """Median µs per message of signing, verifying, and learning a certificate."""
    name = vehicle_principal(1)
    with tempfile.TemporaryDirectory() as tmp:
        directory = create_authority(Path(tmp) / "keys", [name])
        identity = load_identity(directory, name)
        authority = load_trust(directory)
    contents = [i.to_bytes(8, "big") + bytes(content_bytes - 8) for i in range(messages)]
    times_s = [100.0 + 0.001 * i for i in range(messages)]
    sign_us, verify_us, learn_us = [], [], []
    for _ in range(ROUNDS):
        start = time.perf_counter()
        signed = [
            sign(identity, c, t, kind=MessageKind.BEACON)
            for c, t in zip(contents, times_s, strict=True)
        ]
        sign_us.append((time.perf_counter() - start) / messages * 1e6)
        verifier = Verifier(authority, certificates=[identity.certificate])
        start = time.perf_counter()
        for s, c, t in zip(signed, contents, times_s, strict=True):
            assert verifier.accept(s, c, kind=MessageKind.BEACON, sender=name, now_s=t)
        verify_us.append((time.perf_counter() - start) / messages * 1e6)
        fresh = [Verifier(authority) for _ in range(max(1, messages // 10))]
        start = time.perf_counter()
        for receiver in fresh:
            assert receiver.learn(identity.certificate_der) == identity.digest
        learn_us.append((time.perf_counter() - start) / len(fresh) * 1e6)
    return {
        "sign_us": statistics.median(sign_us),
        "verify_us": statistics.median(verify_us),
        "learn_certificate_us": statistics.median(learn_us),
    }


def main() -> None:
    """Print the figures, one per line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--messages", type=int, default=2000)
    parser.add_argument("--content-bytes", type=int, default=200)
    args = parser.parse_args()
    figures = measure(max(1, args.messages), max(8, args.content_bytes))
    print(f"messages per round: {args.messages}, content {args.content_bytes} bytes")
    print(f"sign:                 {figures['sign_us']:8.1f} µs per message")
    print(f"verify:               {figures['verify_us']:8.1f} µs per message (all checks)")
    print(f"learn a certificate:  {figures['learn_certificate_us']:8.1f} µs (once per signer)")


if __name__ == "__main__":
    main()
