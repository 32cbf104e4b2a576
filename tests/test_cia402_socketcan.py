"""The cia402 profile over real SocketCAN (vcan0): controller and drive as two processes.

Skipped with the reason where the kernel has no CAN or there is no vcan0; ``make test-socketcan`` runs
it on a real vcan0 (natively or in the qemu VM, where TDC_HIL_IN_VM=1: Python is 15-20x slower there,
so the lockstep limits are wide and function is checked, never timing). On SocketCAN a port does not
hear its own frames, so a second SYNC producer would be counted by the controller too.
"""

from __future__ import annotations

import pytest
from conftest import CAN_CHANNEL, S4, cli_json, socketcan_skip_reason

_reason = socketcan_skip_reason(CAN_CHANNEL)
pytestmark = [pytest.mark.socketcan, pytest.mark.skipif(_reason is not None, reason=_reason or "")]
SHORT = ["--set", "experiment.duration=1.0", "--profile", "cia402"]
VM_LIMITS = ["--set", "runtime.lockstep_timeout=30", "--set", "drive.watchdog_periods=30000"]


def test_cia402_lockstep_over_vcan0_equals_the_embedded_run() -> None:
    ref = cli_json("run", "-e", str(S4), "-c", "tdcivf", "--no-log", *SHORT)["runs"][0]
    got = cli_json("run", "-e", str(S4), "-c", "tdcivf", "--bus", CAN_CHANNEL, "--mode", "lockstep", "--no-log",
                   *SHORT, *VM_LIMITS, timeout=600)["runs"][0]
    assert got["bus"] == CAN_CHANNEL and got["ticks"] == ref["ticks"] == 1000
    for key in ("max_abs_error_rad", "mean_abs_error_rad", "rms_error_rad"):
        assert got[key] == ref[key], key
    assert got["frames"]["late_replies"] == 0 and got["timing"]["lost_replies"] == 0
