"""The project's exception tree.

Everything a user can cause (a bad file, a bad key, a bus that does not exist) is a
:class:`UserError`: the CLI prints its message as one line and exits with status 2.
Faults on the bench while a run is going (the drive stops answering, a NaN torque) are
:class:`BenchFault`: the run stops safely, the log is finished and the CLI exits with 1.
"""

from __future__ import annotations

import os
from pathlib import Path


class TdcHilError(Exception):
    """Base of every error tdc-hil raises on purpose."""


class UserError(TdcHilError):
    """Something the user typed or pointed at is wrong. One line, exit status 2."""


class ConfigError(UserError):
    """A configuration file or ``--set`` override is invalid (names file and key path)."""


class BusError(UserError):
    """A bus spec cannot be parsed or the bus cannot be opened."""


class LogFileError(UserError):
    """An MCAP log is missing, truncated beyond use, corrupt or not MCAP at all."""


class CodecError(TdcHilError):
    """A CAN frame does not decode: wrong id, wrong length, bad checksum, non-finite value."""


class BenchFault(TdcHilError):
    """The bench failed safe during a run (drive lost, torque invalid, too many lost replies)."""

    def __init__(self, cause: str, message: str) -> None:
        super().__init__(message)
        self.cause = cause


class Interrupted(TdcHilError):
    """The run was stopped by SIGINT or SIGTERM; the log was finished cleanly."""

    def __init__(self, signame: str) -> None:
        super().__init__(f"interrupted by {signame}")
        self.signame = signame


def output_file(path: str) -> Path:
    """``path`` as a file we may write: its directory exists and is writable, and it is not a directory
    itself; otherwise a one-line :class:`UserError`."""
    out = Path(path)
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise UserError(f"{path}: directory {parent} does not exist")
    if out.is_dir():
        raise UserError(f"{path}: is a directory, not a file name")
    if not os.access(parent, os.W_OK):
        raise UserError(f"{path}: directory {parent} is not writable")
    return out
