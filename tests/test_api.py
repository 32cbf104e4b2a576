"""The Python API (tdc_hil.api, issue 19): what it returns is what the command line prints for the same
run, it reads damaged logs as far as they go and says so, and every public name is documented."""

from __future__ import annotations

import inspect
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from conftest import ROOT, S4, cli_json

import tdc_hil
from tdc_hil.errors import BenchFault, ConfigError, UserError

SHORT = ["experiment.duration=1.5"]


def deterministic(run: dict[str, Any]) -> dict[str, Any]:
    """A run's JSON without what the wall clock decides (its timing, its drive's pid, its file name)."""
    return {k: v for k, v in run.items() if k not in {"timing", "drive_pid", "mcap"}}


def test_run_equals_the_cli_json_of_the_same_run(tmp_path: Path) -> None:
    """Lockstep on the embedded bench: the API's figures are the CLI's, and so are its logs' ticks."""
    doc = cli_json("run", "-c", "pid,tdcivf", "--set", SHORT[0], "--out", str(tmp_path / "cli"))
    runs = tdc_hil.run(S4, "pid,tdcivf", overrides=SHORT, out=tmp_path / "api")
    assert [r.controller for r in runs.results] == ["pid", "tdcivf"] and runs.fault is None
    mine = runs.as_json()["runs"]
    assert [deterministic(r) for r in mine] == [deterministic(r) for r in doc["runs"]]
    assert runs["tdcivf"].ticks == 1500 and runs["tdcivf"].tracking.max == doc["runs"][1]["max_abs_error_rad"]
    for theirs, ours in zip(doc["runs"], runs.results, strict=True):
        a, b = tdc_hil.open_log(theirs["mcap"]), tdc_hil.open_log(ours.mcap)
        same = [f for f in a.fields if f not in {"rtt", "lateness"}]    # the wall clock's
        assert a.fields == b.fields and np.array_equal(a.ticks[same], b.ticks[same])   # every tick, to the bit
        assert np.array_equal(a.frames[["id", "dlc", "data", "is_tx"]], b.frames[["id", "dlc", "data", "is_tx"]])
        # info and compare: the CLI's JSON is the API's
        assert cli_json("info", theirs["mcap"]) == tdc_hil.info(theirs["mcap"])
    paths = [r["mcap"] for r in doc["runs"]]
    assert cli_json("compare", *paths)["runs"] == tdc_hil.compare(paths)


def test_an_experiment_object_with_overrides_in_memory(tmp_path: Path) -> None:
    """load_experiment applies --set overrides the way the CLI does; the result runs as it is."""
    exp = tdc_hil.load_experiment(S4, ["controller.gamma=0", *SHORT], "tdcivf")
    assert exp.controllers.tdcivf is not None and exp.controllers.tdcivf.gamma == 0.0
    ours = tdc_hil.run(exp, "tdcivf", log=False)["tdcivf"]
    theirs = cli_json("run", "-c", "tdcivf", "--no-log", "--set", "controller.gamma=0", "--set", SHORT[0])
    assert ours.tracking.max == theirs["runs"][0]["max_abs_error_rad"] and ours.mcap is None
    assert ours.tracking.max > tdc_hil.run(S4, "tdcivf", overrides=SHORT, log=False)["tdcivf"].tracking.max
    with pytest.raises(UserError, match="overrides apply to an experiment file"):
        tdc_hil.run(exp, "tdcivf", overrides=["controller.gamma=1"], log=False)


def test_user_errors_are_the_projects_exceptions(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="unknown controller 'lqr'"):
        tdc_hil.run(S4, "lqr", log=False)
    with pytest.raises(ConfigError, match="no_such_key"):
        tdc_hil.load_experiment(S4, ["experiment.no_such_key=1"])
    with pytest.raises(UserError):
        tdc_hil.open_log(tmp_path / "missing.mcap")
    with pytest.raises(UserError):
        tdc_hil.run(S4, "pid", bus="nonsense:", log=False)


def test_a_fault_comes_back_with_the_runs_and_raises_on_request() -> None:
    """A run that failed safe is a result, not an exception; raise_for_fault makes it one."""
    runs = tdc_hil.run(S4, "pid", overrides=["drive.position_limits=[-0.01, 0.01]", *SHORT], log=False)
    assert runs.fault is not None and runs.results[0].fault is not None
    with pytest.raises(BenchFault):
        runs.raise_for_fault()


@pytest.fixture(scope="module")
def tdcivf_log(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tdc_hil.run(S4, "tdcivf", out=tmp_path_factory.mktemp("api")).raise_for_fault()["tdcivf"].mcap
    assert path is not None
    return path


def test_log_ticks_frames_metadata(tdcivf_log: str) -> None:
    log = tdc_hil.open_log(tdcivf_log)
    ticks = log.ticks
    assert ticks.dtype.names == log.fields and ticks.shape == (6000,)
    assert np.array_equal(ticks["theta"], log.column("theta"))
    assert np.array_equal(ticks["error"], ticks["theta_d"] - ticks["theta"])
    assert {"tde_estimate", "ivf_torque", "injection_torque"} <= set(log.fields)
    frames = log.frames
    assert frames.dtype == tdc_hil.FRAME_DTYPE and log.summary is not None
    received = frames[~frames["is_tx"]]
    ids, counts = np.unique(received["id"], return_counts=True)
    per_id = dict(zip(ids.tolist(), counts.tolist(), strict=True))
    assert per_id[0x701] + per_id[0x710] == log.summary["frames"]["heartbeats"]   # drive's and sensor's
    assert per_id[0x181] == log.summary["frames"]["replies"] == 6002        # an encoder reply a command
    assert np.unique(frames["id"][frames["is_tx"]]).tolist() == [0x201]
    assert int(frames["is_tx"].sum()) == 6003                               # 6000 ticks, introduction, enable
    messages = log.messages()
    assert len(messages) == len(frames) and all(isinstance(m, can.Message) for m in messages[:10])
    assert [m.timestamp for m in messages] == sorted(m.timestamp for m in messages)
    tx = [m for m in messages if not m.is_rx]
    assert len(tx) == int(frames["is_tx"].sum()) and messages[0].channel == "can0"   # the embedded bench's default
    assert log.messages(channel="vcan7")[0].channel == "vcan7"
    assert log.controller == "tdcivf" and log.run["controller"] == "tdcivf" and log.fault is None
    assert log.summary is not None and log.summary["max_abs_error_rad"] == float(np.abs(ticks["error"]).max())
    assert log.config["controllers"]["tdcivf"]["gamma"] == 50.0
    assert not log.truncated and not log.damaged and log.missing_ticks == 0
    assert "complete" in repr(log)


def test_dataframes(tdcivf_log: str) -> None:
    pd = pytest.importorskip("pandas", reason="pandas is the [pandas] extra (installed with [test])")
    log = tdc_hil.open_log(tdcivf_log)
    df = log.to_dataframe()
    assert list(df.columns) == list(log.fields) and len(df) == 6000 and df.index.name == "t"
    assert np.array_equal(df["torque"].to_numpy(), log.ticks["torque"])
    frames = log.frames_dataframe()
    assert len(frames) == len(log.frames) and set(frames["direction"]) == {"tx", "rx"}
    assert isinstance(frames, pd.DataFrame)


def test_dataframes_without_pandas_say_how_to_get_it(tdcivf_log: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pandas", None)        # import pandas now raises ImportError
    with pytest.raises(UserError, match=r"tdc-hil\[pandas\]"):
        tdc_hil.open_log(tdcivf_log, frames=False).to_dataframe()


def test_a_truncated_log_says_it_is_truncated(tdcivf_log: str, tmp_path: Path) -> None:
    """The writer killed mid-run: what is in the file reads, and the API says the rest is missing."""
    data = Path(tdcivf_log).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.5)])
    log = tdc_hil.open_log(cut)
    assert log.truncated and "truncated" in repr(log)
    assert 500 < log.ticks.shape[0] < 6000 and log.summary is None     # the summary is written last
    full = tdc_hil.open_log(tdcivf_log).ticks
    assert np.array_equal(log.ticks, full[: log.ticks.shape[0]])
    assert tdc_hil.info(cut)["truncated"] is True


def test_sweep_equals_the_cli_sweep(tmp_path: Path) -> None:
    exp = tmp_path / "gamma.yaml"
    exp.write_text(S4.read_text() + "\nsweep:\n  controllers: [tdcivf]\n  parameter: controller.gamma\n"
                                    "  values: [0, 50]\n")
    ours = tdc_hil.sweep(exp, SHORT, out=tmp_path / "api", report=False)
    theirs = cli_json("sweep", str(exp), "--set", SHORT[0], "--out", str(tmp_path / "cli"))

    def figures(doc: dict[str, Any]) -> list[tuple[str, float]]:
        return [(c["name"], c["max_abs_error_rad"]) for c in doc["cases"]]

    assert figures(ours) == figures(theirs) and len(ours["cases"]) == 2 and not ours["failed"]


def test_every_public_name_is_documented_and_typed() -> None:
    """Everything in tdc_hil.__all__: a docstring, and on functions and methods annotated parameters
    and return; every public method and property of the public classes has a docstring too."""
    assert "run" in dir(tdc_hil) and set(tdc_hil.__all__) <= set(dir(tdc_hil))
    undocumented: list[str] = []

    def check_callable(name: str, fn: Any) -> None:
        if not (fn.__doc__ or "").strip():
            undocumented.append(name)
        hints = fn.__annotations__           # strings (postponed evaluation): present is what counts
        for p in inspect.signature(fn).parameters.values():
            if p.name not in {"self", "cls"} and p.name not in hints:
                undocumented.append(f"{name}({p.name}: untyped)")
        if "return" not in hints and fn.__name__ != "__init__":
            undocumented.append(f"{name} -> untyped")

    for name in tdc_hil.__all__:
        obj = getattr(tdc_hil, name)
        if name == "__version__":
            assert isinstance(obj, str) and obj
        elif isinstance(obj, np.dtype):
            assert tdc_hil.api.__doc__ and "FRAME_DTYPE" in Path(tdc_hil.api.__file__).read_text()
        elif inspect.isclass(obj):
            if not (obj.__doc__ or "").strip():
                undocumented.append(name)
            for attr, member in vars(obj).items():
                if attr.startswith("_"):
                    continue
                if isinstance(member, property):
                    if not (member.__doc__ or "").strip():
                        undocumented.append(f"{name}.{attr}")
                elif inspect.isfunction(member):
                    check_callable(f"{name}.{attr}", member)
        else:
            check_callable(name, obj)
    assert not undocumented, undocumented


def test_import_is_light() -> None:
    """``import tdc_hil`` loads no numpy, mcap or python-can: the drive process and the CLI's --help stay
    fast; the API loads on first use."""
    code = ("import sys, tdc_hil; heavy = [m for m in ('numpy', 'mcap', 'can', 'tdc_hil.api') if m in sys.modules]; "
            "print(heavy); tdc_hil.open_log; print('tdc_hil.api' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True).stdout
    assert out.split("\n")[:2] == ["[]", "True"], out


def test_a_run_does_not_load_matplotlib() -> None:
    """The API (what `tdc-hil run` calls) draws no figure, so it does not pay matplotlib's import (about
    half a second): matplotlib loads when a figure is drawn."""
    code = "import sys, tdc_hil.api, tdc_hil.cli; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True).stdout
    assert out.strip() == "False"


def test_unknown_attribute() -> None:
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        tdc_hil.nope  # noqa: B018


def test_the_cli_commands_call_the_api(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
                                       tdcivf_log: str, tmp_path: Path) -> None:
    """Not two code paths: run, info, compare and sweep of the command line go through tdc_hil.api."""
    from tdc_hil import api
    from tdc_hil.cli import main

    called: list[str] = []
    for name in ("run", "info", "compare", "sweep"):
        original = getattr(api, name)
        monkeypatch.setattr(api, name, lambda *a, _f=original, _n=name, **k: (called.append(_n), _f(*a, **k))[1])
    assert main(["run", "-c", "pid", "--no-log", "--json", "--set", SHORT[0]]) == 0
    assert json.loads(capsys.readouterr().out)["runs"][0]["controller"] == "pid"
    assert main(["info", tdcivf_log, "--json"]) == 0 and main(["compare", tdcivf_log, "--json"]) == 0
    exp = tmp_path / "one_case.yaml"
    exp.write_text(S4.read_text() + "\nsweep:\n  controllers: [tdcivf]\n  parameter: controller.gamma\n  values: [0]\n")
    capsys.readouterr()
    assert main(["sweep", str(exp), "--set", SHORT[0], "--out", str(tmp_path / "sweep"), "--json"]) == 0
    assert [c["controller"] for c in json.loads(capsys.readouterr().out)["cases"]] == ["tdcivf"]
    assert called == ["run", "info", "compare", "sweep"]
