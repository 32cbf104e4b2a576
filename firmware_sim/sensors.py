"""Sensor models of the drive: the encoder and the F/T sensor at the tip.

The controller sees the arm only through these: quantised encoder counts and a noisy, biased,
quantised force/torque reading. Noise is seeded, so a lockstep run is reproducible to the bit.
"""

from __future__ import annotations

import random

from tdc_hil.config import FtSensorConfig
from tdc_hil.frames import Codec


class EncoderModel:
    """An absolute multi-turn encoder: the count nearest to the true position."""

    def __init__(self, codec: Codec) -> None:
        self.codec = codec

    def read(self, position: float) -> int:
        return self.codec.counts(position)


class FtSensorModel:
    """A 6-axis F/T sensor at the tip, in a frame with x along the link and y along +theta.

    It measures what the environment (wall, push, a person) applies to the tool: for the single
    link, the tangential force ``tau_s / l`` on y; the radial force and the moments of a point
    contact at the sensor origin are zero. Each reading adds the configured bias and Gaussian noise;
    the frame codec quantises it (0.02 N, 0.001 Nm).
    """

    def __init__(self, cfg: FtSensorConfig, lever_arm: float, seed: int) -> None:
        self.cfg = cfg
        self.lever_arm = lever_arm
        self.rng = random.Random(seed)

    def read(self, interaction_torque: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        c, g = self.cfg, self.rng.gauss
        fn, tn = c.force_noise, c.torque_noise
        fb, tb = c.force_bias, c.torque_bias
        force = (fb[0] + g(0.0, fn), interaction_torque / self.lever_arm + fb[1] + g(0.0, fn), fb[2] + g(0.0, fn))
        moment = (tb[0] + g(0.0, tn), tb[1] + g(0.0, tn), tb[2] + g(0.0, tn))
        return force, moment
