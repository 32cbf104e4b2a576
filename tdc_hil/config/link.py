"""The ``link:`` section: what happens to frames in flight between the controller and its drives.

``link.impairment`` (off by default) is a seeded model of an imperfect bus, one set of settings per
direction (``command``: controller to drive, ``reply``: drive to controller), applied to every frame
of the run's ticks (bring-up and the final disable go through untouched: the study is the control
loop, not the handshake):

* ``delay``: a fixed latency (s), whole or fractional control periods;
* ``jitter``: a random extra latency >= 0 drawn per frame from ``jitter_distribution`` with scale
  ``jitter`` (``uniform`` on [0, jitter]; ``exponential`` with mean ``jitter``; ``half_normal``, the
  absolute value of N(0, jitter^2));
* ``loss``: the fraction of frames lost, either independently (``bernoulli``) or in bursts
  (``gilbert_elliott``: a two-state chain whose bad state loses every frame and good state none,
  with the stationary loss rate ``loss`` and a mean run of ``burst_length`` frames lost in a row);
* ``reorder``: the fraction of frames held back one extra control period, so that the next frame
  overtakes them.

How the model acts in each clock (lockstep: in simulated time, exactly and repeatably; realtime: on
top of what the machine does) is :mod:`tdc_hil.wire.impairment`'s docstring.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal


def _m(doc: str = "", unit: str = "", **bounds: float) -> dict[str, Any]:
    return {"doc": doc, "unit": unit, **bounds}


@dataclass(frozen=True)
class PathImpairmentConfig:
    """What one direction of the link does to each frame."""

    delay: float = field(default=0.0, metadata=_m("fixed latency of every frame", "s", ge=0, le=1.0))
    jitter: float = field(default=0.0, metadata=_m("scale of the random extra latency", "s", ge=0, le=1.0))
    jitter_distribution: Literal["uniform", "exponential", "half_normal"] = "uniform"
    loss: float = field(default=0.0, metadata=_m("fraction of frames lost (stationary rate)", "", ge=0, lt=1))
    loss_model: Literal["bernoulli", "gilbert_elliott"] = "bernoulli"
    burst_length: float = field(
        default=4.0, metadata=_m("gilbert_elliott: mean number of frames lost in a row", "frames", ge=1))
    reorder: float = field(
        default=0.0, metadata=_m("fraction of frames held back one extra control period (overtaken by the next)",
                                 "", ge=0, le=1))

    def __post_init__(self) -> None:
        if self.loss_model == "gilbert_elliott" and self.loss > 0.0:
            # P(good -> bad) = loss / (burst_length (1 - loss)) must be a probability
            if self.loss / (self.burst_length * (1.0 - self.loss)) > 1.0:
                raise ValueError(f"gilbert_elliott: loss {self.loss} with burst_length {self.burst_length} is not "
                                 "reachable (needs loss <= burst_length / (burst_length + 1))")

    @property
    def active(self) -> bool:
        return self.delay > 0.0 or self.jitter > 0.0 or self.loss > 0.0 or self.reorder > 0.0


@dataclass(frozen=True)
class ImpairmentConfig:
    """A seeded model of an imperfect bus: ``command`` (controller to drive) and ``reply`` (drive to
    controller) frames, each direction with its own settings and its own random streams."""

    command: PathImpairmentConfig = PathImpairmentConfig()
    reply: PathImpairmentConfig = PathImpairmentConfig()
    seed: int = 1


@dataclass(frozen=True)
class LinkConfig:
    """The path between the controller and its drives."""

    impairment: ImpairmentConfig | None = None
