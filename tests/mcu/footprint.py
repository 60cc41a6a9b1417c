#!/usr/bin/env python3
"""Section sizes of an ELF32 image (.vector_table, .text, .rodata, .data,
.bss, .uninit), read from its section headers. usage: footprint.py ELF [--json]"""

import json
import struct
import sys

SECTIONS = (".vector_table", ".text", ".rodata", ".data", ".bss", ".uninit")


def sizes(path):
    b = open(path, "rb").read()
    if b[:4] != b"\x7fELF" or b[4] != 1:
        raise SystemExit(f"{path}: not an ELF32 file")
    shoff, = struct.unpack_from("<I", b, 0x20)
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", b, 0x2E)
    heads = [struct.unpack_from("<IIIIIIIIII", b, shoff + i * shentsize) for i in range(shnum)]
    strtab = heads[shstrndx]
    def name(off):
        start = strtab[4] + off
        return b[start:b.index(b"\0", start)].decode()
    out = {s: 0 for s in SECTIONS}
    for h in heads:
        n = name(h[0])
        if n in out:
            out[n] = h[5]
    return out


if __name__ == "__main__":
    s = sizes(sys.argv[1])
    if "--json" in sys.argv:
        print(json.dumps(s))
    else:
        for k, v in s.items():
            print(f"{k:14} {v:8d} bytes")
