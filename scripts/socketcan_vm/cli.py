"""The command line: pick the native path or the VM, byte-compile first, map failures to exit codes."""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from .common import EXIT_NO_SOCKETCAN, EXIT_USAGE, Unavailable, run, say
from .native import host_af_can, run_native
from .vm import run_vm

REPO = Path(__file__).resolve().parents[2]
SKIP_DIRS = ("logs", "build", "dist", "node_modules", "venv")


def source_dirs(repo: Path) -> list[Path]:
    """The repository's top-level folders with Python files (no venvs, no hidden or build folders)."""
    return [
        d
        for d in sorted(repo.iterdir())
        if d.is_dir()
        and not d.name.startswith((".", "_"))
        and not (d / "pyvenv.cfg").exists()
        and d.name not in SKIP_DIRS
        and any(d.glob("*.py"))
    ]


def byte_compile(python: str, repo: Path) -> None:
    """Byte-compile the repo's Python folders with the venv's python: cheap, and it saves a lot inside the VM."""
    dirs = source_dirs(repo)
    if not dirs:
        return
    t0 = time.monotonic()
    try:
        p = run([python, "-m", "compileall", "-q", "-j", "0", *map(str, dirs)], timeout=120)
    except subprocess.TimeoutExpired:
        say("compileall timed out; continuing")
        return
    say(
        f"byte-compiled {', '.join(d.name for d in dirs)} in {time.monotonic() - t0:.1f} s"
        f"{'' if p.returncode == 0 else ' (some files failed to compile; pytest will report them)'}"
    )


def precollect(python: str, pytest_args: Sequence[str], cwd: Path | str) -> None:
    """Collect the tests on the host once, bytecode allowed, so pytest's assertion-rewritten test modules
    are cached beside them: inside the VM, rewriting them took 33 s of collection instead of 11 s.

    Harmless when it fails (arguments that do not suit ``--collect-only``): the VM then rewrites them.
    """
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    cmd = [python, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", *pytest_args]
    t0 = time.monotonic()
    try:
        p = run(cmd, timeout=120, cwd=cwd, env=env)
    except subprocess.TimeoutExpired:
        say("collecting the tests on the host timed out; continuing")
        return
    say(
        f"collected the tests on the host in {time.monotonic() - t0:.1f} s (pytest's rewritten modules cached)"
        f"{'' if p.returncode == 0 else f' (pytest --collect-only status {p.returncode}; the VM will say why)'}"
    )


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="socketcan_runner.py",
        description="Run pytest on a real SocketCAN vcan0: natively, or inside a throw-away qemu VM.",
        usage="%(prog)s [--venv .venv] [--timeout SECONDS] [--force-vm] -- PYTEST_ARGS...",
    )
    ap.add_argument("--venv", default=".venv", help="virtualenv whose python runs pytest (default .venv)")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds for the test run (default 900)")
    ap.add_argument("--force-vm", action="store_true", help="use the VM even if the host kernel has AF_CAN")
    ap.add_argument("--kernel", help="boot this kernel image instead of the cached one (debugging)")
    ap.add_argument("pytest_args", nargs=argparse.REMAINDER, help="arguments after -- go to pytest")
    ns = ap.parse_args(list(argv))
    if ns.pytest_args and ns.pytest_args[0] == "--":
        ns.pytest_args = ns.pytest_args[1:]
    return ns


def main(argv: Sequence[str] | None = None) -> int:
    ns = parse_args(sys.argv[1:] if argv is None else argv)
    venv = os.path.abspath(ns.venv)
    python = os.path.join(venv, "bin", "python")
    if not os.access(python, os.X_OK):
        say(f"ERROR: {python} not found: create the virtualenv first (--venv)")
        return EXIT_USAGE
    pytest_args: list[str] = ns.pytest_args
    timeout: float = ns.timeout
    try:
        ok, why = host_af_can()
        if ok and not ns.force_vm:
            say(f"host kernel {os.uname().release}: {why}; running natively")
            return run_native(python, pytest_args, timeout)
        say(f"host kernel {os.uname().release}: {'--force-vm given' if ok else why}; using a qemu VM")
        byte_compile(python, REPO)
        precollect(python, pytest_args, os.getcwd())
        return run_vm(python, venv, pytest_args, timeout, ns.kernel)
    except Unavailable as e:
        say(f"FAILED: SocketCAN could not be obtained: {e}")
        return EXIT_NO_SOCKETCAN
    except subprocess.TimeoutExpired as e:
        say(f"FAILED: SocketCAN could not be obtained: {shlex.join(map(str, e.cmd))} timed out")
        return EXIT_NO_SOCKETCAN
