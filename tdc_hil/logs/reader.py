"""Reading a run's MCAP log back: ticks, frames and metadata, even from a truncated file.

mcap's :class:`~mcap.stream_reader.StreamReader` reads the file record by record, so a file whose
writer was killed mid-chunk still yields every message of every complete chunk before the cut;
``truncated`` says so. A file that is not MCAP, or is corrupt before its first message, is a
:class:`~tdc_hil.errors.LogFileError` (one line, exit 2 at the CLI).
"""

from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tdc_hil.errors import LogFileError
from tdc_hil.logs.ticks import TickLayout
from tdc_hil.logs.writer import FRAMES_TOPIC, TICK_TOPIC, decode_frame_cdr


@dataclass
class RunLog:
    path: str
    metadata: dict[str, dict[str, str]]
    fields: tuple[str, ...]
    ticks: np.ndarray                     # (n, len(fields)) float64
    tick_times_ns: np.ndarray             # log time of each tick
    frames: list[dict[str, Any]] = field(default_factory=list)
    truncated: bool = False
    problem: str = ""

    @property
    def run(self) -> dict[str, str]:
        return self.metadata.get("run", {})

    @property
    def controller(self) -> str:
        return self.run.get("controller", "?")

    @property
    def experiment(self) -> str:
        return self.run.get("experiment", "?")

    @property
    def config(self) -> dict[str, Any]:
        try:
            return json.loads(self.run["config"])  # type: ignore[no-any-return]
        except (KeyError, ValueError) as exc:
            raise LogFileError(f"{self.path}: no run configuration in the log") from exc

    @property
    def summary(self) -> dict[str, Any] | None:
        s = self.metadata.get("summary")
        if not s:
            return None
        try:
            return json.loads(s["result"])  # type: ignore[no-any-return]
        except (KeyError, ValueError):
            return None

    @property
    def fault(self) -> dict[str, str] | None:
        return self.metadata.get("fault")

    def column(self, name: str) -> np.ndarray:
        try:
            return self.ticks[:, self.fields.index(name)]
        except ValueError:
            raise KeyError(name) from None

    def has(self, name: str) -> bool:
        return name in self.fields

    @property
    def layout(self) -> TickLayout:
        """The tick row the log was written with (the number of joints read off its fields)."""
        try:
            return TickLayout.from_fields(self.fields)
        except ValueError as exc:
            raise LogFileError(f"{self.path}: {exc}") from None

    def positions(self) -> np.ndarray:
        """Measured joint positions (rad): (ticks,) for one joint, (ticks, n) for n."""
        return self._joint_columns(self.layout.positions)

    def torques(self) -> np.ndarray:
        """Commanded torques (Nm): (ticks,) for one joint, (ticks, n) for n."""
        return self._joint_columns(self.layout.torques)

    def _joint_columns(self, names: tuple[str, ...]) -> np.ndarray:
        if len(names) == 1:
            return self.column(names[0])
        return np.column_stack([self.column(n) for n in names])


def read_log(path: str | Path, frames: bool = True) -> RunLog:
    """Read ``path``; tolerate truncation, refuse what is not a tdc-hil MCAP log."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    p = Path(path)
    try:
        f = open(p, "rb")  # noqa: SIM115 - closed below
    except FileNotFoundError:
        raise LogFileError(f"{p}: no such file") from None
    except IsADirectoryError:
        raise LogFileError(f"{p}: is a directory, not an MCAP file") from None
    except OSError as exc:
        raise LogFileError(f"{p}: cannot open: {exc.strerror}") from exc
    with f:
        head = f.read(8)
        if head != b"\x89MCAP0\r\n":
            raise LogFileError(f"{p}: not an MCAP file")
        f.seek(0)
        channels: dict[int, str] = {}
        schemas: dict[int, Schema] = {}
        metadata: dict[str, dict[str, str]] = {}
        ticks: list[bytes] = []
        times: list[int] = []
        frame_list: list[dict[str, Any]] = []
        truncated, problem = False, ""
        try:
            for record in StreamReader(f, record_size_limit=1 << 28).records:
                if isinstance(record, Message):
                    topic = channels.get(record.channel_id)
                    if topic == TICK_TOPIC:
                        ticks.append(record.data)
                        times.append(record.log_time)
                    elif topic == FRAMES_TOPIC and frames:
                        frame_list.append(decode_frame_cdr(record.data))
                elif isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    break
        except (McapError, ValueError, struct.error, EOFError, zlib.error, MemoryError, KeyError,
                IndexError, UnicodeDecodeError, OSError) as exc:
            truncated, problem = True, f"{type(exc).__name__}: {exc}".strip()
        except Exception as exc:  # noqa: BLE001 - zstandard raises its own types; report, don't crash
            truncated, problem = True, f"{type(exc).__name__}: {exc}".strip()
    if "run" not in metadata:
        if not ticks and truncated:
            raise LogFileError(f"{p}: corrupt or truncated before any data ({problem})")
        raise LogFileError(f"{p}: not a tdc-hil log (no run metadata)")
    try:
        fields = tuple(json.loads(metadata["run"]["fields"]))
    except (KeyError, ValueError) as exc:
        raise LogFileError(f"{p}: run metadata has no tick field list") from exc
    width = 8 * len(fields) + 4
    good = [t[4:] for t in ticks if len(t) == width]
    if len(good) != len(ticks):
        raise LogFileError(f"{p}: tick messages do not match the tick schema")
    table = np.frombuffer(b"".join(good), dtype="<f8").reshape(len(good), len(fields)) if good else \
        np.zeros((0, len(fields)))
    return RunLog(str(p), metadata, fields, table, np.asarray(times, dtype=np.int64), frame_list, truncated, problem)
