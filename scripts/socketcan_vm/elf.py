"""The few ELF facts the runner needs: a module's ``.modinfo``, a vmlinux's PVH note, vmlinux inside vmlinuz."""

from __future__ import annotations

import contextlib
import gzip
import io
import lzma
import shutil
import struct
import subprocess
from pathlib import Path

ELF_MAGIC = b"\x7fELF"
ELFCLASS64 = 2
SHT_NOBITS = 8
PT_NOTE = 4
XEN_ELFNOTE_PHYS32_ENTRY = 18  # the PVH entry point qemu's -kernel needs to boot a bare vmlinux


def is_elf64(data: bytes) -> bool:
    return data[:4] == ELF_MAGIC and len(data) > 4 and data[4] == ELFCLASS64


def elf_sections(data: bytes) -> dict[str, bytes]:
    """Section name -> contents of a little-endian ELF64 file (NOBITS sections left out)."""
    if not is_elf64(data):
        raise ValueError("not an ELF64 file")
    (e_shoff,) = struct.unpack_from("<Q", data, 0x28)
    e_shentsize, e_shnum, e_shstrndx = struct.unpack_from("<HHH", data, 0x3A)
    shdrs = [struct.unpack_from("<IIQQQQIIQQ", data, e_shoff + i * e_shentsize) for i in range(e_shnum)]
    strtab = shdrs[e_shstrndx]
    names = data[strtab[4] : strtab[4] + strtab[5]]
    out: dict[str, bytes] = {}
    for sh in shdrs:
        name = names[sh[0] : names.index(b"\0", sh[0])].decode()
        if sh[1] != SHT_NOBITS:
            out[name] = data[sh[4] : sh[4] + sh[5]]
    return out


def modinfo(ko: bytes) -> dict[str, str]:
    """A kernel module's ``.modinfo`` as key -> value (the first value of a repeated key)."""
    info: dict[str, str] = {}
    for item in elf_sections(ko).get(".modinfo", b"").split(b"\0"):
        k, sep, v = item.decode(errors="replace").partition("=")
        if sep and k not in info:
            info[k] = v
    return info


def elf_has_pvh_note(data: bytes) -> bool:
    """True when the ELF has XEN_ELFNOTE_PHYS32_ENTRY, which qemu needs to boot a vmlinux with -kernel."""
    if not is_elf64(data):
        return False
    (e_phoff,) = struct.unpack_from("<Q", data, 0x20)
    e_phentsize, e_phnum = struct.unpack_from("<HH", data, 0x36)
    for i in range(e_phnum):
        p_type, _, p_offset, _, _, p_filesz, _, _ = struct.unpack_from(
            "<IIQQQQQQ", data, e_phoff + i * e_phentsize
        )
        if p_type != PT_NOTE:
            continue
        off, end = p_offset, p_offset + p_filesz
        while off + 12 <= end:
            namesz, descsz, ntype = struct.unpack_from("<III", data, off)
            name = data[off + 12 : off + 12 + namesz].rstrip(b"\0")
            if name == b"Xen" and ntype == XEN_ELFNOTE_PHYS32_ENTRY:
                return True
            off += 12 + ((namesz + 3) & ~3) + ((descsz + 3) & ~3)
    return False


def extract_vmlinux(bzimage: bytes) -> bytes | None:
    """The uncompressed ELF vmlinux from a bzImage's xz (or gzip) payload, or None."""
    for magic, kind in ((b"\xfd7zXZ\x00", "xz"), (b"\x1f\x8b\x08", "gz")):
        start = 0
        while (pos := bzimage.find(magic, start)) >= 0:
            start = pos + 1
            try:
                if kind == "xz":
                    out = lzma.LZMADecompressor(format=lzma.FORMAT_XZ).decompress(bzimage[pos:])
                else:
                    out = gzip.GzipFile(fileobj=io.BytesIO(bzimage[pos:])).read()
            except (lzma.LZMAError, OSError, EOFError):
                continue
            if out[:4] == ELF_MAGIC:
                return out
    return None


def read_module(path: Path) -> bytes:
    """A module file's bytes, decompressed when it is ``.ko.xz``, ``.ko.gz`` or ``.ko.zst``."""
    data = path.read_bytes()
    if path.name.endswith(".ko.xz"):
        return lzma.decompress(data)
    if path.name.endswith(".ko.gz"):
        return gzip.decompress(data)
    if path.name.endswith(".ko.zst"):
        with contextlib.suppress(ImportError):
            from compression import zstd  # type: ignore[import-not-found,unused-ignore]  # Python 3.14+

            return bytes(zstd.decompress(data))
        if shutil.which("zstd"):
            return subprocess.run(["zstd", "-dc", str(path)], capture_output=True, check=True).stdout
        raise ValueError(f"cannot decompress {path.name}: no zstd")
    return data
