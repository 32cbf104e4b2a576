"""The project's exception tree (the bottom of the import graph: it imports nothing of ours).

Two families, by who can fix the problem:

* :class:`UserError` -- something a user typed or pointed at is wrong (a bad file, key or value, a
  bus spec that does not parse or a bus that cannot be opened before the run). The CLI prints its
  message as one line and exits with status 2; nothing has been enabled.
* :class:`BenchFault` -- the bench failed safe while a run was going (the drive stopped answering,
  a non-finite torque, the bus went away, the log writer died). The run stops with the torque off,
  the log is finished with a fault record, and the CLI prints one line and exits with 1.

Each class also derives from the builtin it resembles, so callers that know Python but not us can
catch it: a :class:`CodecError` is a ``ValueError``, a :class:`BusFailure` an ``OSError``, a
:class:`BenchTimeout` a ``TimeoutError``.
"""

from __future__ import annotations

import os
from pathlib import Path


class TdcHilError(Exception):
    """Base of every error tdc-hil raises on purpose."""


class UserError(TdcHilError):
    """Something the user typed or pointed at is wrong. One line, exit status 2."""


class ConfigError(UserError, ValueError):
    """A configuration file or ``--set`` override is invalid (names file and key path)."""


class BusSpecError(UserError, ValueError):
    """A bus spec cannot be parsed, or the bus it names cannot be opened (before any run)."""


class LogFileError(UserError, ValueError):
    """An MCAP log is missing, truncated beyond use, corrupt or not MCAP at all."""


class DriveConfigError(UserError):
    """A drive cannot run what the profile needs, found before anything is enabled: a required object
    missing, an unsupported mode, a value it refuses (an SDO abort during configuration). The message
    names the node, the object and the abort code."""


class CodecError(TdcHilError, ValueError):
    """A CAN frame does not decode or a value cannot be encoded: wrong id or length, bad checksum,
    a non-finite or out-of-range value. ``reason`` says which, in one word (``crc``, ``length``,
    ``content``, ``id``, ``value``), so that rejected frames can be counted by reason."""

    def __init__(self, message: str, reason: str = "value") -> None:
        super().__init__(message)
        self.reason = reason


class BenchFault(TdcHilError):
    """The bench failed safe during a run (drive lost or faulted, torque invalid, bus or log lost).

    ``cause`` is a short machine-readable word (``no_drive``, ``bench``, ``bus``, ``interrupted``...)
    recorded in the log's fault record."""

    def __init__(self, cause: str, message: str) -> None:
        super().__init__(message)
        self.cause = cause


class BusFailure(BenchFault, OSError):
    """Sending or receiving failed on a bus that was open: the interface went down or away."""

    def __init__(self, message: str) -> None:
        super().__init__("bus", message)


class LogFailure(BenchFault):
    """The run's log cannot be written any more (the disk is full, the writer process died): the bench
    stops, since a run that is not logged is not the experiment."""

    def __init__(self, message: str) -> None:
        super().__init__("log", message)


class BenchTimeout(BenchFault, TimeoutError):
    """Something the bench waits for did not come in time (a drive's start, its first heartbeat)."""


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
