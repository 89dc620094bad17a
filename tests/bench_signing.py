"""What MAVLink 2 signing costs per frame: pack (encode + sign) and parse (decode + check), signed vs not.

    python -m tests.bench_signing        (also in `make bench`)

A SET_POSITION_TARGET_LOCAL_NED, the service's most frequent frame; each figure is the best of 9
rounds of 5000 frames (the machine is shared: the best round is the least disturbed).
"""
from __future__ import annotations

import time

from quadswarm.signing import MAVLink, SigningState, key_from_passphrase, share

FRAMES, ROUNDS = 5000, 9


def _end(signed: bool) -> MAVLink:
    m = MAVLink(None, srcSystem=255, srcComponent=190)
    m.robust_parsing = True
    if signed:
        s = SigningState()
        s.enable(key_from_passphrase("bench"))
        share(s, m)
    return m


def per_frame(signed: bool) -> tuple[float, float, int]:
    """(pack s, parse s, bytes) per frame."""
    best_pack = best_parse = float("inf")
    for _ in range(ROUNDS):
        enc, dec = _end(signed), _end(signed)
        msg = enc.set_position_target_local_ned_encode(0, 1, 1, 1, 2048, 1, 2, -3, 0, 0, 0, 0, 0, 0, 0, 0)
        t = time.perf_counter()
        frames = [bytes(msg.pack(enc)) for _ in range(FRAMES)]
        best_pack = min(best_pack, (time.perf_counter() - t) / FRAMES)
        t = time.perf_counter()
        for f in frames:
            dec.parse_buffer(f)
        best_parse = min(best_parse, (time.perf_counter() - t) / FRAMES)
        assert dec.signing.goodsig_count == (FRAMES if signed else 0)
    return best_pack, best_parse, len(frames[0])


def main() -> None:
    print("== MAVLink 2 signing, per frame (SET_POSITION_TARGET_LOCAL_NED) ==")
    plain, signed = per_frame(False), per_frame(True)
    for name, i in (("pack", 0), ("parse", 1)):
        print(f"{name:6s} unsigned {plain[i] * 1e6:5.1f} us   signed {signed[i] * 1e6:5.1f} us   "
              f"ratio {signed[i] / plain[i]:.2f}")
    print(f"bytes  unsigned {plain[2]}   signed {signed[2]}")


if __name__ == "__main__":
    main()
