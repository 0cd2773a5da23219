# The signature of a message that carries authority (platoon.security): who signed it, when, and
# ECDSA P-256 / SHA-256 r || s over the canonical bytes of the message with this field left at
# its defaults (IEEE 1609.2 / ETSI TS 103 097). All zero: unsigned (a run without keys).

uint8[8] signer            # HashedId8 of the signer's certificate: first 8 bytes of SHA-256(DER)
int64 generation_time_ns   # lockstep: sim time of the message's step; real time: the system clock (Unix epoch), ns
uint8[64] value            # the signature r || s, big-endian, s in the lower half of the group order
uint8[] certificate        # the signer's DER certificate, attached about once a second; else empty (bytes)
