"""The control laws of the chapter, as pure objects: PID, AFC, IFBIC and TDCIVF in joint space
(any number of joints; the single joint is n = 1), and Cartesian IFBIC/TDCIVF for the planar arm;
and, for the chapter's future work 3, the LuGre model-based friction compensator; with them the
trajectories they track and the planar arm's kinematics.

A law is ``step(measurement) -> torque`` and ``reset()``: no clock, no bus, no file, no process.
Import rule: ``laws`` imports nothing of tdc_hil but ``config`` and ``errors`` (and no clock, socket,
file or process module of the standard library); every other package may import it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

from tdc_hil.config.experiment import CARTESIAN_CONTROLLERS, Experiment
from tdc_hil.errors import ConfigError
from tdc_hil.laws.afc import Afc
from tdc_hil.laws.base import BackwardDifference, ControlLaw, Measurement, flat_names, per_joint
from tdc_hil.laws.cartesian import CartesianIfbic, CartesianTdcivf
from tdc_hil.laws.lugre import LugreCompensator
from tdc_hil.laws.pid import Pid
from tdc_hil.laws.tdc import Ifbic, Tdcivf, impedance_gains
from tdc_hil.laws.trajectories import Circle, Joints, Trajectory, make_trajectory


class LawClass(Protocol):
    """How every law is built: its settings, the period L, the trajectory, the command clamp, the task,
    and the joints (with the link lengths where an impedance task measures the end-effector force)."""

    def __call__(self, cfg: Any, period: float, trajectory: Trajectory, command_limit: float,
                 impedance: bool = False, *, joints: int = 1,
                 link_lengths: Sequence[float] | None = None) -> ControlLaw: ...


LAWS: dict[str, LawClass] = {"pid": Pid, "afc": Afc, "ifbic": Ifbic, "tdcivf": Tdcivf, "lugre": LugreCompensator}
"""The joint-space laws (config.JOINT_CONTROLLERS)."""
CARTESIAN_LAWS: dict[str, LawClass] = {"cartesian_ifbic": CartesianIfbic, "cartesian_tdcivf": CartesianTdcivf}
"""The Cartesian laws (config.CARTESIAN_CONTROLLERS)."""
ALL_LAWS: dict[str, LawClass] = {**LAWS, **CARTESIAN_LAWS}


def _trajectory_for(name: str, exp: Experiment, joints: int) -> Trajectory:
    """The experiment's trajectory in the shape the law needs.

    Cartesian laws need a Cartesian path (``circle``). Joint-space laws: a ``joints`` trajectory must
    list one trajectory per joint (a one-joint list on the single link is that joint's trajectory,
    so the law stays on floats); a single-joint trajectory on n > 1 joints is given to every joint.
    """
    traj = make_trajectory(exp.trajectory)
    if name in CARTESIAN_CONTROLLERS:
        if not isinstance(traj, Circle):
            raise ConfigError(f"trajectory: {name} needs a Cartesian trajectory (kind: circle), "
                              f"not {exp.trajectory.kind!r}")
        return traj
    if isinstance(traj, Circle):
        raise ConfigError(f"trajectory: {name} is a joint-space law; a circle is a Cartesian trajectory "
                          "(use cartesian_ifbic or cartesian_tdcivf, or kind: joints)")
    if isinstance(traj, Joints):
        if len(traj.trajectories) != joints:
            raise ConfigError(f"trajectory.joints: {len(traj.trajectories)} trajectories for {joints} "
                              f"joint{'s' if joints > 1 else ''}")
        return traj.trajectories[0] if joints == 1 else traj
    return traj if joints == 1 else Joints([traj] * joints)


def make_law(name: str, exp: Experiment) -> ControlLaw:
    """The law ``name`` with its gains from the experiment, for the plant's number of joints."""
    cls = ALL_LAWS[name]
    joints = exp.plant.joints
    lengths = getattr(exp.plant, "link_lengths", None)
    if name in CARTESIAN_CONTROLLERS and (joints != 2 or lengths is None):
        raise ConfigError(f"controllers.{name}: a Cartesian law needs the planar arm (plant.kind: planar2)")
    if joints > 1 and exp.plant.sensor_lever is not None and exp.experiment.task == "impedance":
        raise ConfigError(f"controllers.{name}: an impedance task on {joints} independent links (plant.kind: "
                          "links) has no Jacobian for the end-effector force; use a motion task or kind: planar2")
    cfg = exp.controller(name)
    trajectory = _trajectory_for(name, exp, joints)
    try:
        return cls(
            cfg, exp.period, trajectory, exp.experiment.command_limit, exp.experiment.task == "impedance",
            joints=joints, link_lengths=lengths,
        )
    except ValueError as exc:
        raise ConfigError(f"controllers.{name}: {exc}") from None


__all__ = ["ALL_LAWS", "CARTESIAN_LAWS", "LAWS", "Afc", "BackwardDifference", "CartesianIfbic", "CartesianTdcivf", "ControlLaw", "Ifbic",
           "LugreCompensator", "Measurement", "Pid", "Tdcivf", "flat_names", "impedance_gains", "make_law", "per_joint"]
