"""Every example in examples/ runs, as a user runs it, and says what it should (issue 19): the four
scripts as subprocesses from another directory, the notebook through nbclient on a real kernel. The bus
example runs over udp_multicast here (in a private network namespace) and on vcan0 where there is one."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import CAN_CHANNEL, ROOT, STALL_TOLERANT, multicast_group, socketcan_skip_reason

EXAMPLES = ROOT / "examples"


def example(name: str, *args: str, cwd: Path, isolated: bool = False, timeout: float = 300) -> str:
    cmd = [sys.executable, str(EXAMPLES / name), *args]
    if isolated:
        from tdc_hil.host.netns import isolated_command

        cmd = isolated_command(cmd)
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=timeout)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_every_example_is_tested() -> None:
    here = Path(__file__).read_text()
    for path in EXAMPLES.iterdir():
        if path.suffix in {".py", ".ipynb"}:
            assert f'"{path.name}"' in here, f"{path.name} has no test"


def test_section4_comparison(tmp_path: Path) -> None:
    out = example("section4_comparison.py", "--out", str(tmp_path), cwd=tmp_path)
    errors = dict(re.findall(r"^(\w+)\s+max \|e\| ([\d.]+) rad", out, re.M))
    assert errors == {"pid": "0.032787", "afc": "0.018041", "tdcivf": "0.004193"}     # README, `make run`
    figure = tmp_path / "section4_error.png"
    assert figure.stat().st_size > 10_000 and figure.read_bytes()[:4] == b"\x89PNG"
    assert len(list(tmp_path.glob("*.mcap"))) == 3


def test_dataframe_terms(tmp_path: Path) -> None:
    out = example("dataframe_terms.py", "--out", str(tmp_path), cwd=tmp_path)
    assert re.search(r"^max\s+0\.00416", out, re.M), out          # max error (rad), 6000 ticks of TDCIVF
    corr = dict(re.findall(r"^(\w+)\s+(-?[\d.]+)$", out.split("correlation")[1], re.M))
    assert set(corr) == {"tde_estimate", "ivf_torque", "injection_torque", "torque"}
    assert float(corr["ivf_torque"]) > 0.5                         # eq. 22's torque follows the error
    assert (tmp_path / "tdcivf_terms.png").stat().st_size > 10_000
    log = next(tmp_path.glob("*.mcap"))
    again = example("dataframe_terms.py", "--log", str(log), "--out", str(tmp_path), cwd=tmp_path)
    assert again.split("wrote")[0] == out.split("wrote")[0]        # the same log, the same figures


def test_gamma_sweep(tmp_path: Path) -> None:
    out = example("gamma_sweep.py", "--gammas", "0,50,200", cwd=tmp_path)
    rows = [line.split() for line in out.splitlines()[1:]]
    assert [r[0] for r in rows] == ["0", "50", "200"]
    assert rows[1][1] == "0.004193"                                 # the chapter's Gamma: section 4's figure
    maxima = [float(r[1]) for r in rows]
    assert maxima == sorted(maxima, reverse=True)                   # Fig. 6: more Gamma, less error


def _bus_log(tmp_path: Path, bus: str, isolated: bool) -> str:
    tolerant = [a for a in STALL_TOLERANT if a != "--set"]
    out = example("bus_log.py", "--bus", bus, "--out", str(tmp_path), "--duration", "1.5",
                  *(x for kv in tolerant for x in ("--set", kv)), cwd=tmp_path, isolated=isolated)
    assert "1500 ticks, complete" in out
    m = re.search(r"(\d+) frames on (\S+): (.*)", out)
    assert m, out
    counts = {name: int(n) for name, n in re.findall(r"(\w+) (\d+)", m.group(3))}
    assert set(counts) == {"ENCODER_1", "FT_FORCE_16", "FT_TORQUE_16", "HEARTBEAT_1", "HEARTBEAT_16", "TORQUE_CMD_1"}
    assert counts["TORQUE_CMD_1"] == 1503 and counts["ENCODER_1"] == counts["FT_FORCE_16"] == 1502
    assert int(m.group(1)) == sum(counts.values())          # cantools named every frame of the log
    assert re.search(r"first command: \{'torque': 0\.0, 'seq': 1, 'control': 'ENABLE', 'crc': \d+\}", out), out
    return m.group(2)


def test_bus_log_over_udp_multicast(tmp_path: Path) -> None:
    channel = _bus_log(tmp_path, f"udp_multicast:{multicast_group('examples')}", isolated=True)
    assert channel == "can0"       # a udp group is no CAN interface: exports name it can0 (issue 18)


@pytest.mark.socketcan
@pytest.mark.skipif(socketcan_skip_reason(CAN_CHANNEL) is not None, reason=socketcan_skip_reason(CAN_CHANNEL) or "")
def test_bus_log_on_vcan(tmp_path: Path) -> None:
    assert _bus_log(tmp_path, CAN_CHANNEL, isolated=False) == CAN_CHANNEL


def test_notebook(tmp_path: Path) -> None:
    """section4.ipynb, every cell executed in order on an IPython kernel (over IPC, not TCP)."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    from jupyter_client.manager import KernelManager

    nb = nbformat.read(EXAMPLES / "section4.ipynb", as_version=4)
    km = KernelManager(kernel_name="python3", transport="ipc", ip=str(tmp_path / "kernel"))
    nbclient.NotebookClient(nb, km=km, timeout=300, resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "\n".join(str(o.get("data", {}).get("text/plain", o.get("text", ""))) for o in outputs)
    assert "np.float64(0.004193)" in text and "'tdcivf'" in text
    assert any("image/png" in o.get("data", {}) for o in outputs)
