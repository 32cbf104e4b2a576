"""What a drive profile is to the loop: one protocol between the controller and its drives.

A profile owns its codec, how a drive is brought up (found, configured, enabled), what is sent each
tick and which replies complete the tick, how it is disabled, and how the controller reacts to the
drive's faults. The loop, the laws, logging, the timing figures and the reports see only this
interface and :class:`Reply`; they never know which profile ran.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol


@dataclass(slots=True)
class Reply:
    """What came back for the command in flight; a field is None until its frames are in.

    ``positions``: every axis's position (rad), set once all axes answered. ``force``: the F/T
    sensor's force (N, sensor frame: x along the link, y tangential).
    """

    positions: list[float] | None = None
    force: tuple[float, float, float] | None = None


class DriveProfile(Protocol):
    name: str
    seq: int
    """The counter of the tick's command (logged with every tick)."""

    @property
    def reply(self) -> Reply:
        """What has come for the command in flight (reset by :meth:`command`)."""
    notes: list[str]
    """What bring-up and disable want said once (a fault reset, an unconfirmed disable)."""

    def bring_up(self, stop_requested: Callable[[], bool]) -> None:
        """Find the drives, check them, enable them; the first sample is in ``reply`` afterwards.

        Raises :class:`~tdc_hil.errors.BenchFault` (no drive, enable failed, interrupted) or
        :class:`~tdc_hil.errors.UserError` (a drive that cannot run this experiment: refused before
        any torque)."""

    def command(self, torques: Sequence[float]) -> float:
        """Send the tick's torque to every axis (enabled); returns the clock time it went out."""

    def await_reply(self, until: float) -> float | None:
        """Receive until the tick's reply is complete (the clock time then) or ``until`` (None)."""

    def fault(self) -> str | None:
        """Why the drives stopped running the experiment after this tick (one line), or None."""

    def disable(self) -> None:
        """Torque off, best effort, and read in the last frames (so the log holds all of them)."""

    def frames(self) -> dict[str, int]:
        """The run's frame counters, by what each frame was (``frames`` of the run's summary)."""
