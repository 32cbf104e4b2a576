"""Build the compiled hot path: mypyc on tdc_hil.host.native.MODULES, into build/mypyc/ (make native).

    python scripts/build_native.py            build when a source changed since the last build
    python scripts/build_native.py --force    build anyway
    python scripts/build_native.py --check    exit 0 when the build is fresh, 1 when not

Without a C compiler or Python's headers it says so in one line and leaves the hot path in pure
Python (exit 0: the bench works either way, at about half the lockstep speed). The build goes to
build/mypyc.new/ and replaces build/mypyc/ when complete; the manifest records the SHA-256 of every
source mypyc read (the group and the modules of ours it imports), hashed before the build and checked again after it. ``-ffp-contract=off`` keeps the C
compiler from fusing a multiply and an add into one rounding (the source's floats, to the bit).
"""

from __future__ import annotations

import argparse
import ast
import fcntl
import json
import os
import shutil
import sys
import sysconfig
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tdc_hil.host import native  # noqa: E402

OURS = ("tdc_hil", "firmware_sim")
CFLAGS = "-ffp-contract=off"


def sources() -> list[str]:
    """The group's sources and the modules of ours they import directly (what mypyc may have folded
    into the compiled code: a Final constant, a class's declared types), as paths from the root."""
    found = set()
    for name in native.MODULES:
        path = native.source_path(name)
        found.add(path)
        package = name.rpartition(".")[0]
        for node in ast.walk(ast.parse((ROOT / path).read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = package.rsplit(".", node.level - 1)[0] if node.level else ""
                module = ".".join(p for p in (base, node.module or "") if p)
                targets = [module, *(f"{module}.{alias.name}" for alias in node.names)]
            else:
                continue
            for target in targets:
                if target.split(".")[0] in OURS:
                    for candidate in (native.source_path(target), Path(*target.split("."), "__init__.py")):
                        if (ROOT / candidate).is_file():
                            found.add(candidate)
    return sorted(str(p) for p in found)


def class_docs(path: Path) -> dict[str, str]:
    """The module's top-level classes' docstrings (as ``inspect.cleandoc`` gives them)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return {node.name: doc for node in tree.body
            if isinstance(node, ast.ClassDef) and (doc := ast.get_docstring(node)) is not None}


def compiler_missing() -> str | None:
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(cc) is None:
        return f"no C compiler ({cc})"
    include = sysconfig.get_paths()["include"]
    if not (Path(include) / "Python.h").is_file():
        return f"no Python headers ({include}/Python.h)"
    return None


def build(jobs: int) -> dict[str, Any]:
    files = sources()
    hashed = {rel: native.digest(ROOT / rel) for rel in files}
    new = ROOT / "build" / "mypyc.new"
    shutil.rmtree(new, ignore_errors=True)
    new.mkdir(parents=True)
    group = [str(native.source_path(name)) for name in native.MODULES]
    os.environ["CFLAGS"] = f"{os.environ.get('CFLAGS', '')} {CFLAGS}".strip()
    from mypyc.build import mypycify
    from setuptools import Distribution

    t0 = time.monotonic()
    os.chdir(ROOT)
    # mypy with no config file of ours (the lint's strict one is `make lint`'s), following our
    # imports silently: mypyc needs their types, not their diagnostics
    extensions = mypycify(["--config-file=", "--ignore-missing-imports", "--follow-imports=silent", *group],
                          target_dir=str(new / "c"), opt_level=os.environ.get("MYPYC_OPT_LEVEL", "3"))
    # setuptools' build_ext on its own (setup() would read our pyproject.toml, not its business here)
    dist = Distribution({"name": "tdc-hil-native", "ext_modules": extensions})
    dist.verbose = 0                      # not every gcc command line; its warnings and errors still show
    cmd = dist.get_command_obj("build_ext")
    with tempfile.TemporaryDirectory() as temp:
        cmd.build_lib, cmd.build_temp, cmd.parallel = str(new / "lib"), temp, jobs
        cmd.ensure_finalized()
        cmd.run()
    seconds = time.monotonic() - t0
    changed = [rel for rel, want in hashed.items() if native.digest(ROOT / rel) != want]
    if changed:
        raise SystemExit(f"build_native: {changed[0]} changed during the build; run it again")
    lib = new / "lib"
    binaries = {}
    for file in sorted(lib.rglob(f"*{native.abi()}")):
        rel = file.relative_to(lib)
        name = ".".join(rel.parts)[: -len(native.abi())]
        binaries[name] = f"lib/{rel}"      # relative to build/mypyc/
    missing = set(native.MODULES) - set(binaries)
    if missing:
        raise SystemExit(f"build_native: mypyc built no extension for {sorted(missing)}")
    import mypy.version

    docs = {name: class_docs(ROOT / native.source_path(name)) for name in native.MODULES}
    manifest = {"format": native.FORMAT, "abi": native.abi(), "modules": list(native.MODULES),
                "sources": hashed, "binaries": binaries, "docs": docs, "mypy": mypy.version.__version__,
                "cflags": CFLAGS, "seconds": round(seconds, 1)}
    (new / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    final = native.BUILD_DIR
    old = final.with_name("mypyc.old")
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        final.rename(old)
    new.rename(final)
    shutil.rmtree(old, ignore_errors=True)
    return manifest


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="build_native", description=__doc__.split("\n")[0])
    p.add_argument("--force", action="store_true", help="build even when the build is fresh")
    p.add_argument("--check", action="store_true", help="exit 0 when fresh, 1 when not; build nothing")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="C compilations at once")
    a = p.parse_args(argv)
    native.BUILD_DIR.parent.mkdir(parents=True, exist_ok=True)
    with open(native.BUILD_DIR.with_name("mypyc.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)     # one build at a time (make -j, two shells)
        return run(a)


def run(a: argparse.Namespace) -> int:
    binaries, reason = native.check()
    if a.check:
        print(f"compiled hot path: {reason}")
        return 0 if binaries is not None else 1
    if binaries is not None and not a.force:
        print(f"compiled hot path: up to date ({len(native.MODULES)} modules in {native.BUILD_DIR.relative_to(ROOT)})")
        return 0
    why = compiler_missing()
    if why is not None:
        print(f"compiled hot path: {why}; the hot path stays pure Python (about half the lockstep speed)")
        return 0
    print(f"compiled hot path: building {len(native.MODULES)} modules with mypyc ({reason})", flush=True)
    m = build(a.jobs)
    print(f"compiled hot path: built in {m['seconds']} s; {len(m['sources'])} sources hashed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
