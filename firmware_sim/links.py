"""n independent links: the chapter's single link (eqs. 26-30) once per joint, each with its own
parameters, not coupled (:class:`~tdc_hil.config.experiment.LinksConfig`).

Each joint is a :class:`~firmware_sim.plant.FrictionArm` stepped on its own; the plant's state is
the joints' side by side. What the drive reads as arrays (position, velocity) is built per read: six
joints cost six single links and a few small arrays, nothing else.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tdc_hil.config.experiment import LinksConfig, Planar2Config, Plant

from .plant import FrictionArm


class IndependentLinks:
    """n :class:`FrictionArm` joints; ``advance`` holds torque i on joint i."""

    def __init__(self, cfg: LinksConfig) -> None:
        self.cfg = cfg
        self.arms = [FrictionArm(link) for link in cfg.links]

    def reset(self) -> None:
        for arm in self.arms:
            arm.reset()

    def advance(self, torque: Any, duration: float, brake: bool = False) -> None:
        """Torque i (one per joint: a sequence or an array (n,)) on joint i for ``duration``."""
        # Python floats: a link steps several times faster on them than on numpy's scalars
        torques = torque.tolist() if isinstance(torque, np.ndarray) else torque
        if len(torques) != len(self.arms):
            raise ValueError(f"{len(torques)} torques for {len(self.arms)} links")
        for arm, tau in zip(self.arms, torques):
            arm.advance(float(tau), duration, brake)

    @property
    def time(self) -> float:
        return self.arms[0].time

    @property
    def position(self) -> np.ndarray:
        return np.array([arm.position for arm in self.arms])

    @property
    def velocity(self) -> np.ndarray:
        return np.array([arm.velocity for arm in self.arms])

    @property
    def interaction_torque(self) -> np.ndarray:
        """tau_s of each joint (its wall and push through its tip)."""
        return np.array([arm.interaction_torque for arm in self.arms])

    @property
    def tip_torque(self) -> float:
        """What the F/T sensor at the last link's tip measures, as the single link's (force times l)."""
        return self.arms[-1].interaction_torque

    def energy(self) -> float:
        return sum(arm.energy() for arm in self.arms)


def build_plant(cfg: Plant) -> tuple[Any, float]:
    """The plant of a plant section and the lever its F/T sensor reads a torque through (m; 1.0 for
    the planar arm, whose sensor reads a force). One link of ``kind: links`` is the single link."""
    if isinstance(cfg, Planar2Config):
        from .planar_arm import Planar2Arm

        return Planar2Arm(cfg), 1.0
    if isinstance(cfg, LinksConfig):
        plant: Any = FrictionArm(cfg.links[0]) if len(cfg.links) == 1 else IndependentLinks(cfg)
    else:
        plant = FrictionArm(cfg)
    lever = cfg.sensor_lever
    assert lever is not None
    return plant, lever
