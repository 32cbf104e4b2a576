"""The chapter's claims, on its own plant, through the whole bench (frames, drive, lockstep).

Each run is a full closed loop over the embedded virtual bus; numbers are those a user gets from
``tdc-hil run``. Section 3 runs last 10 s (eq. 33), section 4 runs 6 s (Table 1).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from conftest import S3, S4

from tdc_hil.config.files import load_experiment
from tdc_hil.loop.bench import run_one
from tdc_hil.wire.ports import parse_bus_spec

EMBEDDED = parse_bus_spec(None)


@cache
def run(path: str, controller: str, *overrides: str):  # type: ignore[no-untyped-def]
    exp = load_experiment(path, list(overrides), (controller,))
    result, node = run_one(exp, controller, EMBEDDED, "lockstep")
    assert result.fault is None and result.ticks == exp.ticks
    return result, node


def errors(path: str, controller: str, *overrides: str) -> tuple[float, float]:
    r, _ = run(path, controller, *overrides)
    assert r.tracking.unit == "rad"
    return r.tracking.max, r.tracking.mean


def test_fig4_ifbic_error_rises_strictly_with_coulomb() -> None:
    rows = [errors(str(S3), "ifbic", "plant.viscous=10", f"plant.coulomb={cc}") for cc in (0, 5, 10, 20, 30)]
    maxes, means = zip(*rows)
    assert all(a < b for a, b in zip(maxes, maxes[1:])), maxes
    assert all(a < b for a, b in zip(means, means[1:])), means


def test_fig4_ifbic_error_is_flat_in_viscous() -> None:
    rows = [errors(str(S3), "ifbic", "plant.coulomb=20", f"plant.viscous={cv}") for cv in (0, 5, 10, 15)]
    maxes, means = (np.array(x) for x in zip(*rows))
    assert (maxes.max() - maxes.min()) / maxes.min() < 0.10, maxes
    assert (means.max() - means.min()) / means.min() < 0.10, means


def test_fig6_tdcivf_error_falls_strictly_with_gamma() -> None:
    maxes = [errors(str(S3), "tdcivf", "plant.coulomb=20", "plant.viscous=10", f"controller.gamma={g}")[0]
             for g in (0, 10, 20, 40, 80)]
    assert all(a > b for a, b in zip(maxes, maxes[1:])), maxes


def test_fig6_gamma_zero_is_ifbic_to_the_bit() -> None:
    _, a = run(str(S3), "tdcivf", "plant.coulomb=20", "plant.viscous=10", "controller.gamma=0")
    _, b = run(str(S3), "ifbic", "plant.viscous=10", "plant.coulomb=20")
    # same torques every tick, hence the same plant, hence the same everything
    assert a.law.torque == b.law.torque
    ra, _ = run(str(S3), "tdcivf", "plant.coulomb=20", "plant.viscous=10", "controller.gamma=0")
    rb, _ = run(str(S3), "ifbic", "plant.viscous=10", "plant.coulomb=20")
    assert ra.tracking == rb.tracking


def _ivf(cc: int) -> tuple[np.ndarray, np.ndarray]:
    """IVF torque and the arm's (estimated) velocity, tick by tick, for Cv = 10 and the given Cc."""
    exp = load_experiment(str(S3), ["plant.viscous=10", f"plant.coulomb={cc}"], ("tdcivf",))
    rows = []

    class Sink:
        def tick(self, row: tuple[float, ...]) -> None:
            rows.append(row)

    result, node = run_one(exp, "tdcivf", EMBEDDED, "lockstep", sink_factory=lambda fields, pid: Sink())
    assert result.fault is None
    table = np.array(rows)
    col = {name: i for i, name in enumerate(node.fields)}
    return table[:, col["ivf_torque"]], table[:, col["velocity"]]


def test_fig7_ivf_is_idle_without_coulomb_and_acts_at_velocity_reversals() -> None:
    ivf0, _ = _ivf(0)
    ivf20, vel = _ivf(20)
    assert np.abs(ivf20).max() >= 10 * np.abs(ivf0).max(), (np.abs(ivf20).max(), np.abs(ivf0).max())
    # the arm's velocity reversals (where it sticks and breaks away against Coulomb friction)
    moving = np.flatnonzero(vel != 0.0)
    signs = np.sign(vel[moving])
    reversals = moving[np.flatnonzero(signs[1:] != signs[:-1]) + 1]
    assert reversals.size >= 3
    top = np.argsort(np.abs(ivf20))[-20:]  # the 20 largest |IVF torque| ticks
    distance = np.min(np.abs(top[:, None] - reversals[None, :]), axis=1)
    assert np.all(distance <= 25), distance  # within 25 ms of a reversal


def test_fig12b_tdcivf_beats_afc_beats_pid() -> None:
    pid, afc, tdcivf = (errors(str(S4), name)[0] for name in ("pid", "afc", "tdcivf"))
    assert tdcivf < afc < pid, (tdcivf, afc, pid)


def test_the_same_experiment_twice_is_bit_identical() -> None:
    exp = load_experiment(str(S4), [], ("tdcivf",))
    tables = []
    for _ in range(2):
        rows = []

        class Sink:
            def __init__(self, into: list[tuple[float, ...]]) -> None:
                self.into = into

            def tick(self, row: tuple[float, ...]) -> None:
                self.into.append(row)

        result, node = run_one(exp, "tdcivf", EMBEDDED, "lockstep", sink_factory=lambda fields, pid, r=rows: Sink(r))
        table = np.array(rows)
        keep = [i for i, f in enumerate(node.fields) if f not in ("rtt", "lateness")]  # wall-clock figures
        tables.append(table[:, keep])
    assert tables[0].tobytes() == tables[1].tobytes()


@pytest.mark.parametrize("name", ["pid", "afc", "ifbic", "tdcivf"])
def test_every_law_runs_the_paper_arm(name: str) -> None:
    path = S4 if name != "ifbic" else S3
    r, _ = run(str(path), name)
    assert r.tracking.max < 0.05
