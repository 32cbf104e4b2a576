"""``tdc-hil sweep`` and ``tdc-hil report``: the paper's figures as sweeps, through the whole bench.

Every sweep runs once (module-scoped fixtures) as a user runs it, ``tdc-hil sweep EXP --json``. The
section 3 sweeps run 3 s of the eq. (33) reference instead of 10 s, Fig. 12 3 s of Table 1 instead
of 6 s: every claim holds there with the same ordering (the largest errors come in the first 2 s;
see the full-length numbers in the README). The contact sweep runs its full 3 s.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import EXPERIMENTS, S3, assert_one_line_error, cli

SHORT = ("--set", "experiment.duration=3")
NUMBERS = ("max_abs_error_rad", "mean_abs_error_rad", "rms_error_rad", "rms_torque_nm", "peak_torque_nm",
           "peak_ivf_torque_nm", "peak_injection_torque_nm", "ticks", "contact")
SWEEPS = ("fig4_coulomb", "fig4_viscous", "fig6_gamma", "fig7_ivf", "fig12_afc", "contact")


def sweep(name: str, out: Path, *extra: str) -> dict:
    proc = cli("sweep", str(EXPERIMENTS / f"paper_{name}.yaml"), "--out", str(out), "--json", *extra)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    doc["_stderr"] = proc.stderr
    return doc


def numbers(doc: dict) -> dict[str, dict]:
    return {c["name"]: {k: c.get(k) for k in NUMBERS} for c in doc["cases"]}


def column(doc: dict, key: str) -> list[float]:
    return [c[key] for c in doc["cases"]]


@pytest.fixture(scope="module")
def out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("sweeps")


@pytest.fixture(scope="module")
def docs(out: Path) -> dict[str, dict]:
    """Every sweep once, two cases at a time; contact at its full 3 s."""
    return {name: sweep(name, out, "--jobs", "2", *(SHORT if name != "contact" else ())) for name in SWEEPS}


# ------------------------------------------------------------------------------ the claims
def test_fig4_coulomb_max_and_mean_error_rise_strictly(docs: dict[str, dict]) -> None:
    d = docs["fig4_coulomb"]
    assert [c["params"]["plant.coulomb"] for c in d["cases"]] == [0, 5, 10, 20, 30]
    for key in ("max_abs_error_rad", "mean_abs_error_rad"):
        v = column(d, key)
        assert all(a < b for a, b in zip(v, v[1:])), (key, v)


def test_fig4_viscous_error_is_flat(docs: dict[str, dict]) -> None:
    d = docs["fig4_viscous"]
    assert [c["params"]["plant.viscous"] for c in d["cases"]] == [0, 5, 10, 15]
    for key in ("max_abs_error_rad", "mean_abs_error_rad"):
        v = np.array(column(d, key))
        assert (v.max() - v.min()) / v.min() < 0.10, (key, v)


def test_fig6_max_error_falls_strictly_with_gamma(docs: dict[str, dict]) -> None:
    d = docs["fig6_gamma"]
    assert [c["params"]["controller.gamma"] for c in d["cases"]] == [0, 10, 20, 40, 80]
    v = column(d, "max_abs_error_rad")
    assert all(a > b for a, b in zip(v, v[1:])), v


def test_fig7_ivf_acts_with_coulomb_friction_only(docs: dict[str, dict]) -> None:
    ivf = {c["params"]["plant.coulomb"]: c["peak_ivf_torque_nm"] for c in docs["fig7_ivf"]["cases"]}
    assert ivf[20] >= 10 * ivf[0], ivf


def test_fig12_tdcivf_beats_afc_beats_pid(docs: dict[str, dict]) -> None:
    e = {c["controller"]: c["max_abs_error_rad"] for c in docs["fig12_afc"]["cases"]}
    assert e["tdcivf"] < e["afc"] < e["pid"], e


def test_contact_pushes_back_as_the_target_impedance_predicts(docs: dict[str, dict]) -> None:
    """Every run completes without a fault or saturation and ends pushing into the wall with, on
    average, the static force of eq. (9): tau_s = -K_d (theta_d - theta), about -9.9 Nm.

    TDCIVF's impedance behaviour is at least as good as IFBIC's by the chapter's own measure of
    impedance error, the sliding variable s of eq. (20) (its integral error of the target
    dynamics): RMS s over the run, at each C_c.
    """
    cases = {(c["params"]["plant.coulomb"], c["controller"]): c for c in docs["contact"]["cases"]}
    assert len(cases) == 4
    for key, c in cases.items():
        assert "fault" not in c and c["ticks"] == c["ticks_planned"] == 3000, key
        assert c["peak_torque_nm"] < 250.0, key  # never at the command clamp (the drive's limit is 300 Nm)
        k = c["contact"]
        assert k["interaction_torque_settled_nm"] < -5.0, (key, k)
        assert math.isclose(k["interaction_torque_settled_nm"], k["predicted_interaction_torque_nm"], rel_tol=0.05), k
        assert abs(k["predicted_interaction_torque_nm"] + 9.92) < 0.3, k
    for cc in (0, 20):
        assert cases[cc, "tdcivf"]["contact"]["rms_sliding_rad_s"] <= cases[cc, "ifbic"]["contact"]["rms_sliding_rad_s"]
    for law in ("ifbic", "tdcivf"):  # without Coulomb friction both settle on the target impedance
        k = cases[0, law]["contact"]
        assert k["contact_fraction"] == 1.0 and k["impedance_residual_nm"] < 0.1, (law, k)


# ------------------------------------------------------------------- the same numbers again
def test_a_second_run_resumes_every_case_with_the_same_numbers(docs: dict[str, dict], out: Path) -> None:
    first = docs["fig12_afc"]
    assert not any(c["resumed"] for c in first["cases"])
    again = sweep("fig12_afc", out, *SHORT)
    assert [c["resumed"] for c in again["cases"]] == [True] * 3 and again["ran"] == 0
    assert numbers(again) == numbers(first)
    assert [c["mcap"] for c in again["cases"]] == [str(out / "paper_fig12_afc" / f"{n}.mcap")
                                                   for n in ("pid", "afc", "tdcivf")]


def test_a_fresh_run_with_one_job_gives_the_numbers_of_two_jobs(docs: dict[str, dict], tmp_path: Path) -> None:
    fresh = sweep("fig12_afc", tmp_path, *SHORT, "--jobs", "1", "--force")
    assert not any(c["resumed"] for c in fresh["cases"])
    assert numbers(fresh) == numbers(docs["fig12_afc"])  # the fixture ran with --jobs 2


def test_another_setting_is_another_case_hash(docs: dict[str, dict], out: Path) -> None:
    changed = sweep("fig7_ivf", out, "--set", "experiment.duration=1", "--jobs", "2")
    assert not any(c["resumed"] for c in changed["cases"])
    assert {c["hash"] for c in changed["cases"]}.isdisjoint(c["hash"] for c in docs["fig7_ivf"]["cases"])
    back = sweep("fig7_ivf", out, *SHORT, "--jobs", "2")  # and back: runs again, the same numbers as before
    assert numbers(back) == numbers(docs["fig7_ivf"])


def test_dask_local_cluster_gives_the_numbers_of_the_local_executor(docs: dict[str, dict], tmp_path: Path) -> None:
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        d = sweep("fig12_afc", tmp_path, *SHORT, "--executor", "dask", "--scheduler", cluster.scheduler_address)
    assert d["executor"] == "dask" and not any(c["resumed"] for c in d["cases"])
    assert numbers(d) == numbers(docs["fig12_afc"])


def test_progress_is_silent_without_a_terminal_and_under_json(docs: dict[str, dict]) -> None:
    # the bar is drawn on a terminal only (tests/test_progress.py); here stderr is a pipe and --json is on
    assert "paper_fig4_coulomb" not in docs["fig4_coulomb"]["_stderr"] and "cases" not in docs["fig4_coulomb"]["_stderr"]


# ----------------------------------------------------------------------------- the report
def test_every_png_has_labelled_axes_with_units_and_a_legend(docs: dict[str, dict], out: Path) -> None:
    from tdc_hil.study import report
    from tdc_hil.study.figures import axes_problems

    expected = {"fig4_coulomb": {"errors", "metrics"}, "fig4_viscous": {"errors", "metrics"},
                "fig6_gamma": {"errors", "metrics"}, "fig7_ivf": {"errors", "metrics", "ivf"},
                "fig12_afc": {"trajectory"}, "contact": {"contact"}}
    for name, kinds in expected.items():
        exp = f"paper_{name}"
        pngs = {Path(p).name for p in docs[name]["figures"]}
        assert pngs == {f"{exp}_{k}.png" for k in kinds}, (name, pngs)
        for p in docs[name]["figures"]:
            assert Path(p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", p
        records = report.collect_records(report.find_logs(out / exp), out / exp)
        built = report.build_figures(report.group_records(records))
        assert {png for _, png, _, _ in built} == pngs
        for _, png, _, fig in built:
            assert fig.get_axes() and axes_problems(fig) == [], (png, axes_problems(fig))
    for module in (report, sys.modules["tdc_hil.study.figures"]):  # the object API only: headless, no pyplot state
        text = Path(module.__file__).read_text()
        assert "matplotlib.pyplot" not in text and "import pyplot" not in text and ".show(" not in text


def test_report_from_the_logs_reproduces_the_sweeps_table(docs: dict[str, dict], out: Path, tmp_path: Path) -> None:
    for name in ("fig4_coulomb", "contact"):
        log_dir = out / f"paper_{name}"
        proc = cli("report", str(log_dir), "--out", str(tmp_path / name))
        assert proc.returncode == 0, proc.stderr
        again = (tmp_path / name / "report.md").read_text()
        assert again == Path(docs[name]["report"]).read_text()
        assert sorted(p.name for p in (tmp_path / name).glob("*.png")) == sorted(
            Path(p).name for p in docs[name]["figures"])
    text = Path(docs["fig4_coulomb"]["report"]).read_text()
    for c in docs["fig4_coulomb"]["cases"]:  # every case's numbers are in the table
        assert f"| `{c['name']}` |" in text and f"{c['max_abs_error_rad']:.6f}" in text
    assert r"$\tau_s$" in Path(docs["contact"]["report"]).read_text()


# ------------------------------------------------------------------------------ bad input
def test_a_file_without_a_sweep_section_is_a_one_line_error() -> None:
    line = assert_one_line_error(cli("sweep", str(S3)))
    assert "no sweep: section" in line


def test_a_parameter_that_does_not_exist_is_a_one_line_error(tmp_path: Path) -> None:
    text = (EXPERIMENTS / "paper_fig7_ivf.yaml").read_text().replace("parameter: plant.coulomb",
                                                                       "parameter: plant.coulombs")
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    line = assert_one_line_error(cli("sweep", str(bad), "--out", str(tmp_path / "out")))
    assert "plant.coulombs" in line
    assert not (tmp_path / "out").exists()  # refused before anything ran


def test_report_on_a_missing_directory_is_a_one_line_error(tmp_path: Path) -> None:
    line = assert_one_line_error(cli("report", str(tmp_path / "nothing-here")))
    assert "no such directory" in line
    line = assert_one_line_error(cli("report", str(tmp_path)))
    assert "no MCAP logs" in line


def test_dask_missing_is_a_one_line_user_error(monkeypatch: pytest.MonkeyPatch) -> None:
    from tdc_hil.errors import UserError
    from tdc_hil.study.sweep import dask_client

    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import now fails as if not installed
    with pytest.raises(UserError, match="not installed"):
        dask_client("tcp://127.0.0.1:8786")


def test_concurrent_cases_on_a_real_bus_are_refused() -> None:
    line = assert_one_line_error(cli("sweep", str(EXPERIMENTS / "paper_fig7_ivf.yaml"), "--bus", "vcan0",
                                     "--jobs", "2"))
    assert "--jobs 2" in line


# ----------------------------------------------------------------------------- unit pieces
def test_case_names_and_hashes() -> None:
    from tdc_hil.config.files import load_experiment
    from tdc_hil.study.naming import case_name
    from tdc_hil.study.sweep import case_hash

    assert case_name("plant.coulomb", 20, "ifbic") == "coulomb=20_ifbic"
    assert case_name("plant.coulomb", 20.0, "ifbic") == "coulomb=20_ifbic"
    assert case_name("controller.gamma", 0.5, "tdcivf") == "gamma=0.5_tdcivf"
    assert case_name(None, None, "pid") == "pid"
    cfg = load_experiment(str(EXPERIMENTS / "paper_fig12_afc.yaml")).to_dict()
    h = case_hash(cfg, "pid", "lockstep", "embedded")
    other = json.loads(json.dumps(cfg))
    other["controllers"]["afc"]["eta"] = 0.5  # another law's setting, the sweep and its list: same case
    other["sweep"]["controllers"] = ["pid"]
    other["experiment"]["controllers"] = ["pid"]
    assert case_hash(other, "pid", "lockstep", "embedded") == h
    other["controllers"]["pid"]["k"] = 999.0
    assert case_hash(other, "pid", "lockstep", "embedded") != h
    assert case_hash(cfg, "pid", "realtime", "embedded") != h
    assert case_hash(cfg, "pid", "lockstep", "vcan0") != h
