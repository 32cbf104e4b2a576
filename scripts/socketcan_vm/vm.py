"""The throw-away qemu VM (TCG): prepare the cache, boot, stream the guest's output, read back pytest's status."""

from __future__ import annotations

import contextlib
import os
import re
import select
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from .apt import Apt
from .canutils import ensure_can_utils
from .common import (
    EXIT_INTERRUPTED,
    EXIT_TIMEOUT,
    EXIT_VM_FAILED,
    RMEM_DEFAULT,
    SAFE_PATH,
    Unavailable,
    cache_dir,
    locked,
    run,
    say,
)
from .guest import write_guest_script
from .initramfs import ensure_busybox, ensure_initramfs
from .kernel import ensure_kernel

CONSOLE_TAIL_LINES = 40
# The full kernel log costs no measurable boot time here and makes the console tail useful on failures.
KERNEL_LOG_ARGS = os.environ.get("TDC_HIL_VM_KLOG", "loglevel=7")


def ensure_qemu(apt: Apt) -> str:
    qemu = shutil.which("qemu-system-x86_64")
    if qemu is None:
        apt.install("qemu-system-x86")
        qemu = shutil.which("qemu-system-x86_64")
        if qemu is None:
            raise Unavailable("qemu-system-x86 installed but qemu-system-x86_64 is still not on PATH")
    return qemu


def qemu_path_arg(p: Path | str) -> str:
    """A path as a qemu option value (commas doubled)."""
    return str(p).replace(",", ",,")


# TCG's "max" CPU without AVX2. QEMU 7.2's TCG faults (general protection) on numpy 2.4's AVX2 argsort
# (x86-simd-sort's vpgatherqq in _multiarray_umath): in the guest's kernel log, "traps: python general
# protection fault ... in _multiarray_umath", the process dies of SIGSEGV. Without AVX2 numpy runs its
# x86-64-v2 baseline, which TCG emulates correctly (argsort and the rest give the same results).
CPU_MODEL = "max,avx2=off"


def kernel_cmdline(rundir: Path, log_args: str = KERNEL_LOG_ARGS) -> str:
    return (
        f"console=ttyS0 panic=1 {log_args} sysctl.net.core.rmem_default={RMEM_DEFAULT} "
        f"tdchil_run={rundir}"
    )


def qemu_command(qemu: str, image: Path, initrd: Path, rundir: Path) -> list[str]:
    """The qemu command line: multi-threaded TCG on 2 vCPUs (one vCPU cannot keep a 1 kHz loop), the
    kernel console in ``rundir/console.log``, the guest's output on a second serial port (stdout), and
    the host's ``/`` shared over 9p."""
    return [
        qemu,
        "-accel", "tcg,thread=multi",
        "-smp", "2",
        "-cpu", CPU_MODEL,
        "-m", "1024",
        "-M", "q35",
        "-display", "none",
        "-nodefaults",
        "-no-reboot",
        "-kernel", qemu_path_arg(image),
        "-initrd", qemu_path_arg(initrd),
        "-append", kernel_cmdline(rundir),
        "-serial", f"file:{qemu_path_arg(rundir / 'console.log')}",
        "-chardev", "stdio,id=guestout,signal=off",
        "-serial", "chardev:guestout",
        "-virtfs", "local,path=/,mount_tag=hostroot,security_model=none,multidevs=remap",
    ]  # fmt: skip


def clean_console(data: bytes) -> list[str]:
    """Console bytes as lines, without carriage returns and terminal escape codes."""
    text = data.decode(errors="replace").replace("\r", "")
    text = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b[()][A-Za-z0-9]|\x1bc", "", text)
    return text.splitlines()


def tail_file(path: Path, n: int = CONSOLE_TAIL_LINES) -> list[str]:
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            fh.seek(max(0, fh.tell() - 64 * 1024))
            return clean_console(fh.read())[-n:]
    except OSError:
        return []


def print_console_tail(rundir: Path, why: str) -> None:
    lines = tail_file(rundir / "console.log")
    say(f"{why}; last {len(lines)} lines of the guest kernel console:")
    for line in lines:
        print(f"  | {line}", flush=True)
    qerr = tail_file(rundir / "qemu.stderr", 20)
    if qerr:
        say("qemu stderr:")
        for line in qerr:
            print(f"  ! {line}", flush=True)


def make_rundir(cache: Path) -> Path:
    """A fresh folder for one run's files (on the shared root, so the guest reads and writes it)."""
    base = cache / "runs"
    base.mkdir(exist_ok=True)
    for old in base.iterdir():  # left behind by runs that were killed
        with contextlib.suppress(OSError):
            if time.time() - old.stat().st_mtime > 24 * 3600:
                shutil.rmtree(old, ignore_errors=True)
    if not SAFE_PATH.match(str(base)):
        base = Path("/tmp")
    return Path(tempfile.mkdtemp(prefix="tdc-hil-vm-run-", dir=base))


def run_vm(
    python: str, venv: str, pytest_args: Sequence[str], timeout: float, kernel_override: str | None
) -> int:
    """Boot one VM for the whole pytest run; pytest's status, or EXIT_VM_FAILED / EXIT_TIMEOUT."""
    cache = cache_dir()
    (cache / "tmp").mkdir(parents=True, exist_ok=True)
    (cache / "kernels").mkdir(exist_ok=True)
    apt = Apt()
    t0 = time.monotonic()
    with locked(cache / "lock"):
        qemu = ensure_qemu(apt)
        kernel = ensure_kernel(cache, apt)
        busybox = ensure_busybox(cache, apt)
        initrd = ensure_initramfs(cache, kernel, busybox)
        can_utils = ensure_can_utils(cache, apt)
    prep = time.monotonic() - t0
    qver = run([qemu, "--version"]).stdout.splitlines()[0].strip()
    image = Path(kernel_override).absolute() if kernel_override else kernel.image
    say(f"target: qemu VM (TCG software emulation) with a real vcan0; qemu: {qver}")
    say(
        f"guest kernel: {kernel.pkg} {kernel.version} ({kernel.kver}), booting {image}"
        f"{' (PVH ELF)' if kernel.pvh and not kernel_override else ''}; cache {cache} (ready in {prep:.1f} s)"
    )

    rundir = make_rundir(cache)
    try:
        cwd = os.getcwd()
        write_guest_script(rundir, cwd, python, venv, pytest_args, tools=[str(can_utils)])
        cmd = qemu_command(qemu, image, initrd, rundir)
        say(
            f"running in the guest: {shlex.join([python, '-m', 'pytest', *pytest_args])} "
            f"(cwd {cwd}, timeout {timeout:.0f} s)"
        )
        return boot_and_stream(cmd, rundir, timeout)
    finally:
        with contextlib.suppress(OSError):
            shutil.copyfile(rundir / "console.log", cache / "last-console.log")
        shutil.rmtree(rundir, ignore_errors=True)


def boot_and_stream(cmd: list[str], rundir: Path, timeout: float) -> int:
    """Run qemu, copying the guest's output to our stdout as it comes; then read the status files."""
    t0 = time.monotonic()
    deadline = t0 + timeout
    with open(rundir / "qemu.stderr", "wb") as qerr:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=qerr)
    if proc.stdout is None:  # cannot happen with stdout=PIPE; keeps the type checker informed
        raise RuntimeError("qemu started without a stdout pipe")
    fd = proc.stdout.fileno()
    out = sys.stdout.buffer
    timed_out = False
    try:
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                timed_out = True
                break
            ready, _, _ = select.select([fd], [], [], min(remaining, 1.0))
            if not ready:
                continue
            data = os.read(fd, 65536)
            if not data:
                break
            with contextlib.suppress(BrokenPipeError):
                out.write(data)
                out.flush()
    except KeyboardInterrupt:
        proc.kill()
        proc.wait()
        say("interrupted: qemu killed")
        return EXIT_INTERRUPTED
    if timed_out:
        proc.kill()
        proc.wait()
        print(flush=True)
        stage = "during pytest" if (rundir / "pytest-started").exists() else "before pytest started"
        print_console_tail(rundir, f"TIMEOUT after {timeout:.0f} s ({stage}): qemu killed")
        return EXIT_TIMEOUT
    try:
        qrc = proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        qrc = proc.wait()
    elapsed = time.monotonic() - t0
    return read_outcome(rundir, qrc, elapsed)


def read_outcome(rundir: Path, qemu_status: int, elapsed: float) -> int:
    """pytest's status from the run folder, or EXIT_VM_FAILED with the reason and the console's tail."""
    rc_file = rundir / "rc"
    started = (rundir / "pytest-started").exists()
    if rc_file.exists() and started:
        try:
            rc: int | None = int(rc_file.read_text().strip())
        except ValueError:
            rc = None
        if rc is not None:
            uname_file = rundir / "guest-uname"
            uname = uname_file.read_text().strip() if uname_file.exists() else "?"
            say(
                f"done: pytest exited with status {rc} inside the VM (guest kernel {uname}, "
                f"boot+tests {elapsed:.1f} s)"
            )
            return rc
    print(flush=True)
    if started:
        why = "the VM stopped while pytest was running, without an exit status"
    elif rc_file.exists():
        why = f"the guest failed before starting pytest (guest script status {rc_file.read_text().strip()})"
    else:
        why = f"the VM failed to boot or never reached pytest (qemu exit status {qemu_status})"
    print_console_tail(rundir, why)
    return EXIT_VM_FAILED
