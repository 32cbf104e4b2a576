"""The robustness studies' claims where theory makes one (tdc_hil/study/theory.py, studies.py), on short
runs: the TDE stability bound lies where the discrete condition for this plant and its integration
puts it, within a step of Mbar; TDE's error grows with the loop's delay; gains tuned at no delay
lose stability past their predicted delay margin. And the paper's section 4 numbers, to the bit;
a sweep of a gain only some laws have."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from conftest import EXPERIMENTS, S4, cli

from tdc_hil.config.files import load_experiment
from tdc_hil.loop.bench import run_one
from tdc_hil.study import theory
from tdc_hil.wire.ports import parse_bus_spec

EMBEDDED = parse_bus_spec(None)
BOUNDARY = EXPERIMENTS / "robust_tde_boundary.yaml"
BUS = EXPERIMENTS / "robust_bus.yaml"


def run(path: Path, controller: str, *overrides: str) -> Any:
    exp = load_experiment(str(path), list(overrides), (controller,))
    result, node = run_one(exp, controller, EMBEDDED, "lockstep")
    return result, node


@pytest.mark.parametrize("controller", ["ifbic", "tdcivf"])
def test_the_tde_bound_lies_where_the_discrete_condition_puts_it(controller: str) -> None:
    exp = load_experiment(str(BOUNDARY))
    kp, kv, gamma = theory.law_gains(exp, controller)
    link = theory.LinearLink.of(exp)
    predicted = theory.mbar_boundary(link, kp, kv, gamma)
    exact = theory.mbar_boundary(theory.LinearLink.of(exp, "exact"), kp, kv, gamma)
    assert predicted is not None and exact is not None
    step = 0.05
    grid = [round(predicted + k * step, 4) for k in (-2, -1, 1, 2)]   # two steps either side
    verdicts = [_clamped(controller, m) for m in grid]
    assert verdicts == [False, False, True, True], (predicted, grid, verdicts)
    # the continuous condition (Mbar < 2 I) and an exact hold miss the plant's discretisation: both call
    # the grid's point a step below the prediction unstable, and the bench runs it stable
    assert grid[1] > 2.0 and grid[1] > exact


@pytest.mark.parametrize("inertia,delay", [(0.5, 0.0), (2.0, 0.0), (1.0, 0.001)])
@pytest.mark.parametrize("controller", ["ifbic", "tdcivf"])
def test_the_tde_bound_moves_with_the_inertia_and_the_delay_as_predicted(controller: str, inertia: float,
                                                                         delay: float) -> None:
    """The study's other cases (``tdc-hil study tde-boundary``): the arm's inertia halved and doubled,
    and a command delay of a period; two grid steps (0.05 I each, the study's) either side of the
    prediction for the bench's integration are stable below and unstable above."""
    over = [f"plant.inertia={inertia}", f"link.impairment.command.delay={delay}"]
    exp = load_experiment(str(BOUNDARY), over)
    kp, kv, gamma = theory.law_gains(exp, controller)
    predicted = theory.mbar_boundary(theory.LinearLink.of(exp), kp, kv, gamma, delay)
    assert predicted is not None
    step = 0.05 * inertia
    verdicts = [_clamped(controller, round(predicted + k * step, 4), *over) for k in (-2, 2)]
    assert verdicts == [False, True], (predicted, verdicts)
    if delay:   # a period's delay takes more than half the margin: the bound falls below I
        assert predicted < inertia
    else:       # the bound scales with the inertia (r = Mbar / I is what the loop sees)
        ref = theory.mbar_boundary(theory.LinearLink.of(load_experiment(str(BOUNDARY))), kp, kv, gamma)
        assert ref is not None and predicted / inertia == pytest.approx(ref, rel=0.03)


def _clamped(controller: str, mbar: float, *overrides: str) -> bool:
    return clamped(BOUNDARY, controller, "experiment.duration=3", f"controllers.{controller}.mbar={mbar}",
                   *overrides)[0]


def clamped(path: Path, controller: str, *overrides: str) -> tuple[bool, Any]:
    """Whether the run's commands reached the clamp (TDE past its bound grows until it saturates there),
    and its result."""
    exp = load_experiment(str(path), list(overrides), (controller,))
    peak = [0.0]

    class Peak:
        def __init__(self, fields: tuple[str, ...]) -> None:
            self.torque = fields.index("torque")

        def tick(self, row: tuple[float, ...]) -> None:
            peak[0] = max(peak[0], abs(row[self.torque]))

    result, _ = run_one(exp, controller, EMBEDDED, "lockstep", sink_factory=lambda fields, pid: Peak(fields))
    return result.fault is not None or peak[0] >= exp.experiment.command_limit, result


@pytest.mark.parametrize("controller", ["ifbic", "tdcivf"])
def test_tde_error_grows_with_the_loops_delay(controller: str) -> None:
    errors = [run(BUS, controller, "experiment.duration=2", f"link.impairment.command.delay={d}")[0].tracking.max
              for d in (0.0, 0.001, 0.002, 0.003)]
    assert all(a < b for a, b in zip(errors, errors[1:])), errors


def test_gains_tuned_at_no_delay_lose_stability_past_their_predicted_margin() -> None:
    tuned = ("controllers.tdcivf.mbar=0.64", "controllers.tdcivf.gamma=160")
    exp = load_experiment(str(BUS), list(tuned))
    kp, kv, gamma = theory.law_gains(exp, "tdcivf")
    margin = theory.delay_boundary(theory.LinearLink.of(exp), 0.64, kp, kv, gamma)
    assert margin is not None and 0.001 < margin < 0.0015
    stable, before = clamped(BUS, "tdcivf", "experiment.duration=3", *tuned, "link.impairment.command.delay=0.001")
    gone, after = clamped(BUS, "tdcivf", "experiment.duration=3", *tuned, "link.impairment.command.delay=0.0015")
    assert not stable and gone, (before.tracking, after.tracking)
    assert after.tracking.mean > 10 * before.tracking.mean
    hand_gone, hand = clamped(BUS, "tdcivf", "experiment.duration=3", "link.impairment.command.delay=0.0015")
    assert not hand_gone and hand.tracking.mean < after.tracking.mean / 2   # the chapter's Mbar = 0.1 has the margin


# ------------------------------------------------------------------------------ the paper
# the section 4 figures (max, mean, RMS |e|) of main before this branch, as float.hex()
SECTION_4 = {"pid": ("0x1.0c9652e9acaf4p-5", "0x1.44be191bce289p-7", "0x1.d73d160f53fc1p-7"),
             "afc": ("0x1.2796ae0a39738p-6", "0x1.62a54864dae33p-9", "0x1.2b775c8d6efcfp-8"),
             "tdcivf": ("0x1.12d0d95046330p-8", "0x1.5b3b057155366p-11", "0x1.17180b8cfb627p-10")}


@pytest.mark.parametrize("controller", sorted(SECTION_4))
def test_the_section_4_numbers_are_unchanged_to_the_bit(controller: str) -> None:
    result, _ = run(S4, controller)
    t = result.tracking
    assert (t.max.hex(), t.mean.hex(), t.rms.hex()) == SECTION_4[controller]  # PID 0.032787, AFC 0.018041, TDCIVF 0.004193


# --------------------------------------------------------- a gain that only some laws have
def test_a_sweep_of_a_gain_some_laws_lack_runs_them_once_as_a_reference(tmp_path: Path) -> None:
    from tdc_hil.study import report
    from tdc_hil.study.figures import axes_problems

    text = (EXPERIMENTS / "paper_fig6_gamma.yaml").read_text().replace("controllers: [tdcivf]\n\nplant",
                                                                        "controllers: [pid, tdcivf]\n\nplant")
    text = text.replace("  values: [0, 10, 20, 40, 80]\n  controllers: [tdcivf]",
                        "  values: [0, 40]\n  controllers: [pid, tdcivf]")
    text = text.replace("controllers:\n  ifbic:", "controllers:\n  pid:\n    k: 1000.0\n  ifbic:")
    path = tmp_path / "gamma_and_pid.yaml"
    path.write_text(text)
    proc = cli("sweep", str(path), "--out", str(tmp_path / "out"), "--json", "--set", "experiment.duration=1")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert [(c["name"], c.get("reference", False)) for c in doc["cases"]] == [
        ("pid_reference", True), ("gamma=0_tdcivf", False), ("gamma=40_tdcivf", False)]
    assert doc["cases"][0]["params"] == {}
    records = report.collect_records(report.find_logs(tmp_path / "out"), tmp_path / "out")
    built = {png: fig for _, png, _, fig in report.build_figures(report.group_records(records))}
    fig = built["paper_fig6_gamma_metrics.png"]
    assert axes_problems(fig) == []
    labels = [t.get_text() for t in fig.get_axes()[0].get_legend().get_texts()]
    assert "PID (reference)" in labels
    ref_line = next(ln for ln in fig.get_axes()[0].get_lines() if ln.get_label() == "PID (reference)")
    assert set(ref_line.get_ydata()) == {doc["cases"][0]["max_abs_error_rad"]}   # horizontal, at PID's error
    assert "| `pid_reference` | PID | reference |" in Path(doc["report"]).read_text()
    table = cli("sweep", str(path), "--out", str(tmp_path / "out"), "--set", "experiment.duration=1")  # resumed
    assert table.returncode == 0, table.stderr
    row = next(line for line in table.stdout.splitlines() if line.startswith("pid_reference"))
    assert row.split()[:3] == ["pid_reference", "pid", "reference"]
