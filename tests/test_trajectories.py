"""Reference trajectories: eq. (33) and the Table 1 quintic segments, with exact derivatives."""

from __future__ import annotations

import numpy as np
import pytest

from tdc_hil.laws.trajectories import Eq33, Hold, QuinticSegments


def numeric(traj, t: float, h: float = 1e-5) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    p = lambda x: traj.sample(x)[0]  # noqa: E731
    v = lambda x: traj.sample(x)[1]  # noqa: E731
    return (p(t + h) - p(t - h)) / (2 * h), (v(t + h) - v(t - h)) / (2 * h)


@pytest.mark.parametrize("t", [0.1, 0.77, 1.3, 2.5, 4.9, 8.0])
def test_eq33_derivatives(t: float) -> None:
    traj = Eq33(0.15, 5.0)
    pos, vel, acc = traj.sample(t)
    w = 2 * np.pi / 5.0
    assert pos == pytest.approx(0.15 * (1 - np.exp(-w * t)) * np.sin(w * t))
    nv, na = numeric(traj, t)
    assert vel == pytest.approx(nv, rel=1e-6, abs=1e-9)
    assert acc == pytest.approx(na, rel=1e-5, abs=1e-7)


def test_table1_segments() -> None:
    traj = QuinticSegments((0.0, 0.1, -0.1, 0.1, -0.1, 0.1, -0.1, 0.0, 0.0), 0.75)
    assert traj.end_time == 6.0
    for i, q in enumerate((0.0, 0.1, -0.1, 0.1, -0.1, 0.1, -0.1, 0.0, 0.0)):
        p, v, a = traj.sample(i * 0.75)
        assert p == pytest.approx(q, abs=1e-12)
        assert v == pytest.approx(0.0, abs=1e-12) and a == pytest.approx(0.0, abs=1e-9)
    for t in (0.3, 1.1, 2.9, 4.4):
        nv, na = numeric(traj, t)
        _, v, a = traj.sample(t)
        assert v == pytest.approx(nv, rel=1e-6, abs=1e-9) and a == pytest.approx(na, rel=1e-5, abs=1e-7)
    assert traj.sample(7.0) == (0.0, 0.0, 0.0)
    assert Hold(0.3).sample(1.0) == (0.3, 0.0, 0.0)
