"""``tdc-hil tune``: section 2.6 as a procedure the bench carries out (tdc_hil/study/tune.py).

The procedure runs once per module on 1.5 s of the section 4 run (the rule and its stops do not depend
on the length; the README has the full-length numbers), as a user runs it; the tests read its JSON
document and its files."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import EXPERIMENTS, S4, cli, cli_json

from tdc_hil.study.measures import torque_noise_ratio

SHORT = ("--set", "experiment.duration=1.5")
KEY = "max_abs_error_rad"


def tune(out: Path, *args: str) -> dict[str, Any]:
    proc = cli("tune", *args, "--out", str(out), "--json", timeout=600)
    assert proc.returncode == 0, proc.stderr
    doc: dict[str, Any] = json.loads(proc.stdout)
    return doc


@pytest.fixture(scope="module")
def out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("tune")


@pytest.fixture(scope="module")
def single(out: Path) -> dict[str, Any]:
    return tune(out, str(S4), "-c", "tdcivf", "--jobs", "2", *SHORT)


def by_gains(doc: dict[str, Any], **gains: Any) -> dict[str, Any]:
    return next(c for c in doc["candidates"] if all(c["gains"][k] == v for k, v in gains.items()))


# --------------------------------------------------------------------------------- the rule
def test_the_tuned_gains_beat_the_starting_gains_and_the_chapters(single: dict[str, Any]) -> None:
    start, result = single["start"], single["result"]
    assert start["gains"]["mbar"] == 0.01 and start["gains"]["gamma"] == 0.0
    assert result[KEY] < start[KEY] / 10
    hand = cli_json("run", "-e", str(S4), "-c", "tdcivf", "--no-log", *SHORT)["runs"][0]  # Mbar 0.1, Gamma 50
    assert result[KEY] < hand[KEY], (result[KEY], hand[KEY])


def test_step_4_stops_at_the_last_quiet_mbar(single: dict[str, Any]) -> None:
    threshold = single["settings"]["noise_threshold"]
    mbar = single["mbar"]
    chosen = by_gains(single, mbar=mbar, gamma=0.0)
    above = by_gains(single, mbar=mbar * 2, gamma=0.0)
    assert chosen["joints"][0]["noise_ratio"] <= threshold < above["joints"][0]["noise_ratio"]
    rising = sorted((c["gains"]["mbar"], c["joints"][0]["noise_ratio"]) for c in single["step4"])
    quiet = [m for m, noise in rising if noise <= threshold]
    assert mbar == max(quiet) and all(m <= mbar for m in quiet)  # every Mbar up to it was quiet
    assert single["impedance"].startswith("M_d = 1 and K_d = omega_d^2")  # steps 2-3: critically damped
    assert all(c["gains"]["zeta"] == 1.0 for c in single["candidates"])


def test_step_5_stops_where_the_error_stops_improving_or_a_limit_is_reached(single: dict[str, Any]) -> None:
    s = single["settings"]
    gamma = single["gamma"]
    steps = sorted(((c["gains"]["gamma"], c) for c in single["step5"]), key=lambda p: p[0])
    gammas = [g for g, _ in steps]
    i = gammas.index(gamma)
    assert gammas[0] == 0.0 and i > 0
    err = [c["joints"][0][KEY] for _, c in steps]
    for k in range(1, i + 1):  # every step up to the chosen Gamma paid off, within the limits
        assert (err[k - 1] - err[k]) / err[k - 1] > s["min_improvement"], (gammas[k], err)
        assert steps[k][1]["joints"][0]["noise_ratio"] <= s["noise_threshold"]
    nxt = steps[i + 1][1]["joints"][0]  # and the next one did not
    improved = (err[i] - err[i + 1]) / err[i]
    assert improved <= s["min_improvement"] or nxt["noise_ratio"] > s["noise_threshold"] or \
        nxt["peak_torque_nm"] >= single["torque_limit_nm"]
    assert single["result"]["gains"]["gamma"] == gamma


def test_the_tuned_file_runs_and_reproduces_the_tuned_error(single: dict[str, Any]) -> None:
    path = Path(single["tuned_file"])
    assert path.read_text().startswith("# Tuned by: tdc-hil tune")
    run = cli_json("run", "-e", str(path), "--no-log")["runs"]
    assert [r["controller"] for r in run] == ["tdcivf"]
    assert run[0][KEY] == single["result"][KEY]  # to the bit


def test_the_report_shows_the_curves_and_the_cost(single: dict[str, Any]) -> None:
    from tdc_hil.study import tune_report
    from tdc_hil.study.figures import axes_problems

    text = Path(single["report"]).read_text()
    assert f"{single['cost']['runs']} runs" in text and "s of runs" in text
    assert {Path(p).name for p in single["figures"]} == {"step4.png", "step5.png", "cost.png"}
    for fig in (tune_report.step4_figure(single), tune_report.step5_figure(single),
                tune_report.cost_figure([single], KEY, "cost")):
        assert axes_problems(fig) == []
    legend = [t.get_text() for ax in tune_report.step4_figure(single).get_axes() for t in ax.get_legend().get_texts()]
    assert any("noise threshold" in t for t in legend) and any("chosen" in t for t in legend)
    cost = single["cost"]
    assert cost["runs"] == len(single["candidates"]) == cost["ran"] and cost["run_seconds"] > 0


def test_a_second_tune_resumes_every_candidate_with_the_same_result(single: dict[str, Any], out: Path) -> None:
    again = tune(out, str(S4), "-c", "tdcivf", "--jobs", "1", *SHORT)
    assert again["cost"]["ran"] == 0 and again["cost"]["resumed"] == again["cost"]["runs"]
    assert again["gains"] == single["gains"] and again["result"][KEY] == single["result"][KEY]


# -------------------------------------------------------------------------------- per joint
def test_each_joint_of_the_arm_is_tuned_on_its_own_measure(out: Path) -> None:
    doc = tune(out, str(EXPERIMENTS / "planar2_joints.yaml"), "-c", "tdcivf", "--jobs", "2", "--mbar-start", "0.02",
               "--gamma-start", "10", "--set", "experiment.duration=1.5")
    threshold = doc["settings"]["noise_threshold"]
    mbar = doc["mbar"]
    assert isinstance(mbar, list) and len(mbar) == 2 and mbar[0] > mbar[1]  # the shoulder carries more inertia
    base = by_gains(doc, mbar=mbar, gamma=[0.0, 0.0])
    for j in range(2):
        assert base["joints"][j]["noise_ratio"] <= threshold
        over = [c for c in doc["step4"] if c["gains"]["mbar"][j] == mbar[j] * 2]
        assert over and all(c["joints"][j]["noise_ratio"] > threshold or c["joints"][j]["peak_torque_nm"] >= 150.0
                            for c in over), j
    assert doc["result"][KEY] < doc["start"][KEY] / 10
    assert all(j["noise_ratio"] <= threshold for j in doc["result"]["joints"])


# ---------------------------------------------------------------------------- the search
def test_the_generic_search_keeps_its_budget_and_improves_on_its_start(out: Path) -> None:
    doc = tune(out, str(S4), "-c", "afc", "--budget", "8", "--jobs", "2", *SHORT)
    assert doc["procedure"] == "compass search" and doc["cost"]["runs"] <= 8
    assert doc["start"]["gains"] == {"k": 1000.0, "td": 0.05, "ti": 0.2, "eta": 0.001, "alpha": 0.7}
    assert doc["result"][KEY] < doc["start"][KEY]
    assert Path(doc["tuned_file"]).exists()


def test_bad_rule_settings_are_one_line_errors(tmp_path: Path) -> None:
    from conftest import assert_one_line_error

    line = assert_one_line_error(cli("tune", str(S4), "-c", "tdcivf", "--mbar-factor", "1", "--out", str(tmp_path)))
    assert "--mbar-factor" in line
    line = assert_one_line_error(cli("tune", str(S4), "-c", "afc", "--method", "procedure", "--out", str(tmp_path)))
    assert "procedure" in line


# --------------------------------------------------------------------------- the measure
def test_the_noise_ratio_splits_the_spectrum_at_the_cutoff() -> None:
    rate = 1000.0
    t = np.arange(6000) / rate
    task = 20.0 * np.sin(2 * math.pi * 1.5 * t)
    noise = np.random.default_rng(1).normal(0.0, 1.0, t.size)
    assert torque_noise_ratio(task, rate) < 1e-3
    # white noise: the power above 100 Hz is 4 times that below (400 Hz of the 500)
    assert abs(torque_noise_ratio(noise, rate) - 2.0) < 0.1
    ratio = torque_noise_ratio(task + noise, rate)
    assert abs(ratio - math.sqrt(0.8) / (20.0 / math.sqrt(2))) < 0.01
    assert torque_noise_ratio(np.zeros(100), rate) == 0.0


def test_the_procedure_runs_on_a_dask_cluster_with_the_local_executors_result(tmp_path: Path) -> None:
    from distributed import LocalCluster

    from tdc_hil.study.tune import TuneSettings, tune

    settings = TuneSettings(mbar_start=0.32, gamma_start=40.0, gamma_steps=3)
    common: dict[str, Any] = {"overrides": ["experiment.duration=1"], "progress": False, "report": False}
    local = tune(str(S4), "tdcivf", settings, out=str(tmp_path / "local"), jobs=2, **common)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        remote = tune(str(S4), "tdcivf", settings, out=str(tmp_path / "dask"), executor="dask",
                      scheduler=cluster.scheduler_address, **common)
    assert remote["gains"] == local["gains"] and remote["result"][KEY] == local["result"][KEY]
    assert remote["cost"]["ran"] == remote["cost"]["runs"] > 3
