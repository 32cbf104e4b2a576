"""The guest kernel: Debian's image package unpacked into the cache as a PVH vmlinux and the CAN/9p modules."""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from .apt import Apt, depends
from .common import Unavailable, atomic_write, say
from .elf import elf_has_pvh_note, extract_vmlinux, modinfo, read_module

# Kernel modules: (name, required). Dependencies (netfs, fscache, 9pnet, virtio, ...) are added from each
# module's own .modinfo "depends=" and loaded first, so this also works when Debian reshuffles them.
TARGET_MODULES: list[tuple[str, bool]] = [
    ("virtio_pci", True),
    ("9pnet_virtio", True),
    ("9p", True),
    ("can", True),
    ("can_raw", True),
    ("can_bcm", True),
    ("can_gw", False),
    ("can_dev", False),
    ("vcan", True),
    ("can_isotp", False),
    ("vxcan", False),
    ("can_j1939", False),
]


@dataclass
class Kernel:
    """A kernel prepared in the cache: ``dir`` holds the image, ``modules/`` with ``order``, ``info.json``."""

    dir: Path
    kver: str
    pkg: str
    version: str
    image: Path
    pvh: bool


def module_name(filename: str) -> str:
    """``can-raw.ko.xz`` -> ``can_raw``: the name the kernel and ``depends=`` use."""
    return re.sub(r"\.ko(\.(xz|gz|zst))?$", "", filename).replace("-", "_")


def load_order(
    targets: Iterable[tuple[str, bool]],
    available: Mapping[str, bytes] | Callable[[str], bytes | None],
    builtin: Iterable[str] = (),
) -> list[tuple[str, bool]]:
    """The order to insmod the targets and their dependencies in: each module after what it depends on.

    ``available`` gives a module's (decompressed) bytes by normalized name, or None where the package has
    no such file. A module built into the kernel needs no file. A missing required module raises
    :class:`Unavailable`; a missing optional one is left out. Required targets are visited first, so a
    dependency shared with a required module is required.
    """
    get: Callable[[str], bytes | None] = available.get if isinstance(available, Mapping) else available
    built = {b.replace("-", "_") for b in builtin}
    order: list[tuple[str, bool]] = []
    seen: set[str] = set()

    def visit(name: str, required: bool, chain: tuple[str, ...]) -> None:
        name = name.replace("-", "_")
        if name in seen:
            return
        if name in chain:
            raise Unavailable(f"module dependency cycle: {' -> '.join(chain + (name,))}")
        data = get(name)
        if data is None:
            seen.add(name)
            if name not in built and required:
                raise Unavailable(f"the kernel package has no module {name} (needed for 9p/CAN)")
            return
        for dep in filter(None, modinfo(data).get("depends", "").split(",")):
            visit(dep, required, chain + (name,))
        seen.add(name)
        order.append((name, required))

    for name, required in sorted(targets, key=lambda t: not t[1]):
        visit(name, required, ())
    return order


def load_kernel(d: Path) -> Kernel | None:
    try:
        info = json.loads((d / "info.json").read_text())
        k = Kernel(d, info["kver"], info["pkg"], info["version"], d / info["image"], info["pvh"])
    except (OSError, ValueError, KeyError):
        return None
    return k if k.image.is_file() and (d / "modules" / "order").is_file() else None


def image_package(apt: Apt) -> str:
    """The full kernel image package that ``linux-image-amd64`` depends on, e.g. linux-image-6.1.0-50-amd64."""
    apt.known("linux-image-amd64")
    deps = depends(apt.show("linux-image-amd64"))
    pkg = next((d for d in deps if d.startswith("linux-image-")), None)
    if pkg is None:
        raise Unavailable(f"cannot tell which kernel image package linux-image-amd64 depends on ({deps})")
    return pkg


def build_kernel(cache: Path, apt: Apt) -> Kernel:
    """Download and unpack the kernel package; keep only the bootable image and the modules the VM loads."""
    pkg = image_package(apt)
    version = apt.known(pkg)
    work = Path(tempfile.mkdtemp(prefix="kernel-", dir=cache / "tmp"))
    try:
        root = apt.download_extract(pkg, work)
        modroot = root / "lib/modules"
        kvers = [d.name for d in modroot.iterdir() if d.is_dir()] if modroot.is_dir() else []
        if len(kvers) != 1:
            raise Unavailable(f"{pkg}: expected one lib/modules/<version> folder, found {kvers}")
        kver = kvers[0]
        moddir = modroot / kver
        vmlinuz = root / "boot" / f"vmlinuz-{kver}"
        if not vmlinuz.is_file():
            raise Unavailable(f"{pkg} has no boot/vmlinuz-{kver}")
        out = work / "out"
        (out / "modules").mkdir(parents=True)
        bz = vmlinuz.read_bytes()
        vmlinux = extract_vmlinux(bz)
        if vmlinux is not None and elf_has_pvh_note(vmlinux):
            (out / "vmlinux").write_bytes(vmlinux)
            image, pvh = "vmlinux", True
        else:
            say("warning: no PVH-capable vmlinux inside vmlinuz; booting the compressed bzImage (slower)")
            (out / "bzImage").write_bytes(bz)
            image, pvh = "bzImage", False
        del bz, vmlinux

        index: dict[str, Path] = {}
        for f in moddir.rglob("*.ko*"):
            index.setdefault(module_name(f.name), f)
        bfile = moddir / "modules.builtin"
        builtin = [module_name(Path(line).name) for line in bfile.read_text().split()] if bfile.is_file() else []
        loaded: dict[str, bytes] = {}

        def get(name: str) -> bytes | None:
            if name not in loaded and name in index:
                loaded[name] = read_module(index[name])
            return loaded.get(name)

        try:
            order = load_order(TARGET_MODULES, get, builtin)
        except Unavailable as e:
            raise Unavailable(f"{pkg}: {e}") from e
        for name, _ in order:
            (out / "modules" / f"{name}.ko").write_bytes(loaded[name])
        (out / "modules" / "order").write_text(
            "".join(f"{n} {'required' if r else 'optional'}\n" for n, r in order)
        )
        info = {
            "kver": kver,
            "pkg": pkg,
            "version": version,
            "image": image,
            "pvh": pvh,
            "modules": [n for n, _ in order],
        }
        (out / "info.json").write_text(json.dumps(info))
        final = cache / "kernels" / f"{pkg}_{version}"
        if final.exists():
            shutil.rmtree(final)
        os.replace(out, final)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    k = load_kernel(final)
    if k is None:
        raise Unavailable(f"the kernel prepared in {final} cannot be read back")
    say(f"cached kernel {pkg} {version} ({k.image.name}, {len(order)} modules) in {final}")
    return k


def ensure_kernel(cache: Path, apt: Apt) -> Kernel:
    """The cached kernel, prepared on first use (delete the cache to pick up a newer one)."""
    cur = cache / "kernel-current"
    if cur.is_file():
        k = load_kernel(cache / "kernels" / cur.read_text().strip())
        if k is not None:
            return k
    k = build_kernel(cache, apt)
    atomic_write(cur, k.dir.name + "\n")
    for old in (cache / "kernels").iterdir():  # an older kernel left by a previous runner version
        if old != k.dir:
            shutil.rmtree(old, ignore_errors=True)
    return k
