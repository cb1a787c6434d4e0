"""Damage one compressed value array of a .usdc so that it opens but a read fails.

Run as a script (``python damage_crate.py SRC DST PRIM``) so that a parser crash while
searching cannot take the test process down. Crate files keep integer arrays (face
counts and indices) LZ4-compressed and read them lazily: flipping 8 bytes inside one
makes ``Usd.Stage.Open`` succeed and ``Get()`` raise ``TfFastCompression`` errors, the
production case of issue #17 (a truncated file fails at open instead).
"""

import os
import struct
import sys

from pxr import Tf, Usd


def main(src: str, dst: str, prim: str) -> int:
    data = open(src, "rb").read()
    toc = struct.unpack("<q", data[16:24])[0]
    first_section = min(struct.unpack("<q", data[toc + 8 + i * 32 + 16:toc + 8 + i * 32 + 24])[0]
                        for i in range(struct.unpack("<q", data[toc:toc + 8])[0]))
    # a compressed array is (uint64 count, uint64 compressed size, LZ4 bytes); damage the
    # middle of the bytes only, so no count or size is corrupted (a huge count would make
    # the reader allocate gigabytes before failing)
    candidates = []
    for o in range(88, first_section - 16):
        count, size = struct.unpack("<QQ", data[o:o + 16])
        if 16 <= count < 10_000_000 and 16 <= size and o + 16 + size <= first_section:
            candidates.append(o + 16 + size // 2 - 4)
    for start in candidates:
        damaged = bytearray(data)
        for j in range(start, start + 8):
            damaged[j] ^= 0xA5
        trial = f"{dst}.{start}.usdc"
        with open(trial, "wb") as fh:
            fh.write(damaged)
        try:
            stage = Usd.Stage.Open(trial)
            try:
                for attr in stage.GetPrimAtPath(prim).GetAttributes():
                    attr.Get()
            except Tf.ErrorException as exc:
                if "Decompress" in str(exc):
                    os.replace(trial, dst)
                    return 0
        except Tf.ErrorException:
            pass  # damage found at open: not the case wanted
        os.remove(trial)
    return 1


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:4]))
