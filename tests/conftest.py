"""Shared fixtures. The suite is meant to run inside a private network namespace (``make test``
does that); tests that put udp_multicast on a bus check it and wrap their subprocesses otherwise."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXPERIMENTS = ROOT / "configs" / "experiments"
S3 = EXPERIMENTS / "paper_s3.yaml"
S4 = EXPERIMENTS / "paper_s4.yaml"
IN_VM = os.environ.get("TDC_HIL_IN_VM") == "1"
# For realtime function tests (not timing tests): this host stalls a vCPU for up to ~250 ms
# (benchmarks), and a stall can make a law run the arm away (README, Performance). The trips these
# widen have their own tests (test_faults, test_drive).
STALL_TOLERANT = ["--set", "drive.watchdog_periods=2000", "--set", "runtime.max_missed_replies=2000",
                  "--set", "drive.velocity_limit=1000", "--set", "drive.position_limits=[-1000, 1000]"]


def seq_of(fid: int, data: bytes) -> int | None:
    """The seq a cyclic frame carries (commands, encoders and F/T frames), else None."""
    from tdc_hil.wire.frames import Function, classify

    entry = classify(fid)
    if entry is None or len(data) != 8:
        return None
    if entry[0] in (Function.TORQUE_CMD, Function.ENCODER):
        return int.from_bytes(data[4:6], "little")
    if entry[0] in (Function.FT_FORCE, Function.FT_TORQUE):
        return int.from_bytes(data[6:8], "little")
    return None


def multicast_group(worker: str = "") -> str:
    """A multicast group per test process, so parallel or leftover runs never share a bus."""
    n = (os.getpid() % 200) + 10
    return f"239.74.{n}.{(hash(worker) % 200) + 10}"


def cli(*args: str, timeout: float = 300, env: dict[str, str] | None = None,
        isolated: bool = False) -> subprocess.CompletedProcess[str]:
    """Run ``tdc-hil ARGS`` as a user would; ``isolated`` wraps it in a private network namespace."""
    cmd = [sys.executable, "-m", "tdc_hil", *args]
    if isolated:
        from tdc_hil.host.netns import isolated_command

        cmd = isolated_command(cmd)
    full_env = dict(os.environ)
    full_env.update(env or {})
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=full_env)


def cli_json(*args: str, **kw) -> dict:  # type: ignore[no-untyped-def]
    proc = cli(*args, "--json", **kw)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def assert_one_line_error(proc: subprocess.CompletedProcess[str], status: int = 2) -> str:
    """The contract for user errors: exit status, one line on stderr, no traceback."""
    assert proc.returncode == status, (proc.returncode, proc.stdout, proc.stderr)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    return lines[0]


@pytest.fixture()
def tmp_logs(tmp_path: Path) -> Path:
    d = tmp_path / "logs"
    d.mkdir()
    return d


def socketcan_skip_reason(channel: str = "vcan0") -> str | None:
    """Why SocketCAN tests cannot run here (None when ``channel`` is a usable CAN interface)."""
    import socket

    if not hasattr(socket, "AF_CAN"):
        return "this Python has no AF_CAN"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return f"kernel has no SocketCAN ({exc}); run `make test-socketcan` for a real vcan0"
    try:
        s.bind((channel,))
    except OSError as exc:
        return f"no {channel} ({exc}); `make test-socketcan` creates one (natively or in a VM)"
    finally:
        s.close()
    return None


CAN_CHANNEL = os.environ.get("TDC_HIL_CAN_CHANNEL", "vcan0")
