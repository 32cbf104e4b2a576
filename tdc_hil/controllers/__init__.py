"""The four control laws of the chapter, as pure objects: PID, AFC, IFBIC and TDCIVF."""

from __future__ import annotations

from ..config import Experiment
from ..trajectories import make_trajectory
from .afc import Afc
from .base import BackwardDifference, ControlLaw, Measurement
from .pid import Pid
from .tdc import Ifbic, Tdcivf

LAWS: dict[str, type[ControlLaw]] = {"pid": Pid, "afc": Afc, "ifbic": Ifbic, "tdcivf": Tdcivf}


def make_law(name: str, exp: Experiment) -> ControlLaw:
    """The law ``name`` with its gains from the experiment."""
    cls = LAWS[name]
    return cls(  # type: ignore[call-arg]
        exp.controller(name),
        exp.period,
        make_trajectory(exp.trajectory),
        exp.experiment.command_limit,
        exp.experiment.task == "impedance",
    )


__all__ = ["LAWS", "Afc", "BackwardDifference", "ControlLaw", "Ifbic", "Measurement", "Pid", "Tdcivf", "make_law"]
