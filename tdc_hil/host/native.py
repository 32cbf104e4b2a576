"""The compiled hot path: the lockstep tick's modules built by mypyc, loaded as one group or not at all.

``make`` builds :data:`MODULES` with mypyc (``scripts/build_native.py``) into ``build/mypyc/``: one
extension per module, the group's shared library, and ``manifest.json`` with the SHA-256 of every
source the build read (the group's modules and every module of ours they import, transitively).
:func:`install` runs at ``import tdc_hil`` and ``import firmware_sim``, before any of the group can
be imported: when the manifest matches this interpreter's ABI, lists the same modules and every
source still hashes the same, a finder at the front of ``sys.meta_path`` serves the group's modules
from their extensions; otherwise every one of them loads from source. All or nothing, because
compiled modules call each other natively: one module left stale would still be called by the rest.

The compiled code computes the same floats as the source (no fused multiply-add: the build passes
``-ffp-contract=off``; tests/test_native.py compares the logs of both, and runs the recorded-number
tests from the source). Where they differ for a user: a compiled class takes no attribute it does
not declare; only the classes marked ``@mypyc_attr(allow_interpreted_subclasses=True)`` may be
subclassed by interpreted code (the plants' base and the arm, the drive node, the controller node,
the embedded port), and a subclass's class-level value of an attribute the compiled base declares
is not seen by the base's compiled methods (set it in ``__init__``). The control laws are not in the
group: they are what a user reads and extends (compiled as Python classes, as they would have to be
for that, the tick measured slower: 51 436 against 56 565 ticks/s).

``TDC_HIL_NATIVE``: ``0`` loads the source (pure Python) even when the build is fresh; ``1`` requires
the compiled group (one line on stderr and exit status 2 when it cannot load: benchmarks, tests
that measure it); unset or ``auto``: the compiled group when it is fresh, else the source.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any, NamedTuple

# The one-axis lockstep tick but the law (benchmarks.profile_tick): the plant and the drive, the frame
# codec and the embedded port, the controller node and its parts, the trajectories.
MODULES: tuple[str, ...] = (
    "firmware_sim.plant",
    "firmware_sim.drive",
    "firmware_sim.sensors",
    "tdc_hil.wire.frames",
    "tdc_hil.wire.embedded",
    "tdc_hil.loop.controller",
    "tdc_hil.loop.link",
    "tdc_hil.loop.measure",
    "tdc_hil.loop.tdc.profile",
    "tdc_hil.loop.tdc.replies",
    "tdc_hil.laws.trajectories",
)

ENV = "TDC_HIL_NATIVE"
ROOT = Path(__file__).resolve().parents[2]
BUILD_DIR = ROOT / "build" / "mypyc"
FORMAT = 1


class Status(NamedTuple):
    """Whether the group loads compiled, and why not when it does not (a NamedTuple: dataclasses'
    import, through inspect, is 20 ms of every process's start)."""

    compiled: bool
    reason: str           # what was loaded, or why the source was

    def describe(self) -> str:
        if self.compiled:
            return f"compiled (mypyc, {len(MODULES)} modules)"
        return f"pure Python ({self.reason})"


class _Loader(importlib.machinery.ExtensionFileLoader):
    """An extension of the group, and its classes' docstrings back (mypyc's classes have none or a
    filler; the build keeps them in the manifest, so ``help()`` on a compiled law still cites its
    equations; a compiled method's docstring is lost)."""

    def __init__(self, fullname: str, path: str, docs: dict[str, str]) -> None:
        super().__init__(fullname, path)
        self.docs = docs

    def exec_module(self, module: ModuleType) -> None:
        super().exec_module(module)
        for name, doc in self.docs.items():
            cls = getattr(module, name, None)
            if isinstance(cls, type) and cls.__doc__ != doc:     # none, or "mypyc filler docstring"
                try:
                    cls.__doc__ = doc
                except (AttributeError, TypeError):   # an immutable type: it stays without
                    pass


class _Finder:
    """Serves exactly the built group's modules (and its shared library) from their extensions (a
    meta path finder by its one method: importlib.abc itself costs 17 ms of every process's start)."""

    def __init__(self, binaries: dict[str, Path], docs: dict[str, dict[str, str]]) -> None:
        self.binaries = binaries
        self.docs = docs

    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        file = self.binaries.get(fullname)
        if file is None:
            return None
        loader = _Loader(fullname, str(file), self.docs.get(fullname, {}))
        return importlib.util.spec_from_file_location(fullname, file, loader=loader)


def source_path(module: str) -> Path:
    """The source file of one of our modules, relative to the project's root."""
    return Path(*module.split(".")).with_suffix(".py")


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def abi() -> str:
    """The extension suffix of this interpreter (what a built extension must match)."""
    return importlib.machinery.EXTENSION_SUFFIXES[0]


def check(root: Path = ROOT, build_dir: Path = BUILD_DIR) -> tuple[dict[str, Path] | None, str]:
    """The group's extensions by module name when the build is fresh, else None; and why."""
    binaries, reason, _ = _check(root, build_dir)
    return binaries, reason


def _check(root: Path, build_dir: Path) -> tuple[dict[str, Path] | None, str, dict[str, dict[str, str]]]:
    manifest = build_dir / "manifest.json"
    try:
        m: Any = json.loads(manifest.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None, "not built: make native", {}
    except (OSError, ValueError) as e:
        return None, f"{manifest} unreadable: {e}", {}
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        return None, "the build is of another format: make native", {}
    if m.get("abi") != abi():
        return None, f"built for {m.get('abi')}, this interpreter is {abi()}: make native", {}
    if tuple(m.get("modules", ())) != MODULES:
        return None, "the list of compiled modules changed since the build: make native", {}
    for rel, want in m.get("sources", {}).items():
        try:
            got = digest(root / rel)
        except OSError:
            return None, f"{rel} is gone since the build: make native", {}
        if got != want:
            return None, f"{rel} changed since the build: make native", {}
    binaries = {name: build_dir / rel for name, rel in m.get("binaries", {}).items()}
    if set(MODULES) - set(binaries):
        return None, "the build lacks some modules: make native", {}
    for name, file in binaries.items():
        if not file.is_file():
            return None, f"the extension of {name} is gone: make native", {}
    return binaries, "fresh", m.get("docs", {})


_status: Status | None = None


def install() -> Status:
    """Put the compiled group in front of the source when it is fresh (once per process)."""
    global _status
    if _status is not None:
        return _status
    mode = os.environ.get(ENV, "auto").strip().lower()
    if mode not in ("0", "1", "auto", ""):
        _fail(f"{ENV}={mode!r}: use 0 (pure Python), 1 (compiled, or exit) or auto")
    if mode == "0":
        _status = Status(False, f"{ENV}=0")
        return _status
    binaries, reason, docs = _check(ROOT, BUILD_DIR)
    already = [name for name in MODULES if name in sys.modules]
    if binaries is not None and already:
        binaries, reason = None, f"{already[0]} was imported from source before the compiled group"
    if binaries is None:
        if mode == "1":
            _fail(f"{ENV}=1 but the compiled hot path cannot load: {reason}")
        _status = Status(False, reason)
        return _status
    sys.meta_path.insert(0, _Finder(binaries, docs))
    _status = Status(True, "fresh")
    return _status


def status() -> Status:
    """How this process loads the group (installing the finder first if nothing did yet)."""
    return install()


def loaded_compiled() -> list[str]:
    """The group's modules imported so far from an extension (a check for tests and reports)."""
    return [name for name in MODULES
            if name in sys.modules and getattr(sys.modules[name], "__file__", "").endswith(abi())]


def _fail(message: str) -> None:
    print(f"tdc-hil: {message}", file=sys.stderr)
    raise SystemExit(2)
