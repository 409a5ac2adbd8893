#!/usr/bin/env python3
"""Flash and RAM use of a firmware ELF against the STM32F103C8's 64 KiB / 20 KiB.

Reads the ELF's section headers itself (no binutils for ARM needed):
flash = .vector_table + .text + .rodata + .data (its initial values live in flash),
RAM = .data + .bss + .uninit (the stack takes what is left).

Usage: firmware/size.py [--ram-kib N] ELF   (N: the part's RAM, default 20; QEMU's F100 has 8)
"""

import struct
import sys

FLASH, RAM = 64 * 1024, 20 * 1024


def sections(path: str) -> dict[str, int]:
    data = open(path, "rb").read()
    if data[:4] != b"\x7fELF" or data[4] != 1:
        sys.exit(f"{path}: not a 32-bit ELF")
    shoff, = struct.unpack_from("<I", data, 0x20)
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x2E)
    headers = [struct.unpack_from("<IIIIIIIIII", data, shoff + i * shentsize) for i in range(shnum)]
    strtab = headers[shstrndx]
    names = data[strtab[4] : strtab[4] + strtab[5]]
    out = {}
    for h in headers:
        name = names[h[0] : names.index(b"\0", h[0])].decode()
        out[name] = h[5]
    return out


args = sys.argv[1:]
if args[:1] == ["--ram-kib"]:
    RAM = int(args[1]) * 1024
    args = args[2:]
s = sections(args[0])
flash = sum(s.get(n, 0) for n in (".vector_table", ".text", ".rodata", ".data"))
ram = sum(s.get(n, 0) for n in (".data", ".bss", ".uninit"))
print(f"{args[0]}: flash {flash} B of {FLASH} ({100 * flash / FLASH:.0f} %), static RAM {ram} B of {RAM} "
      f"({100 * ram / RAM:.0f} %; the heap included, the stack gets the rest)")
if flash > FLASH or ram > RAM:
    sys.exit("does not fit")
