"""Replay a recorded run: its frames back onto a bus, or its measurements through a control law.

* onto a bus: the frames of one direction (or both) at their original spacing (divided by
  ``speed``), against absolute deadlines; the report gives the replay lateness percentiles. A
  non-virtual interface is refused unless ``allow_hardware``: putting recorded torque commands on a
  real machine must be a deliberate act.
* offline: each tick's recorded measurement (encoder position, F/T interaction torque, stale flag)
  goes through a law built from the log's own resolved config (optionally another law or other
  gains); with the recorded law and gains the torques come out bit for bit the same.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from tdc_hil.config.experiment import CONTROLLER_NAMES
from tdc_hil.config.files import experiment_from_dict
from tdc_hil.config.paths import apply_overrides, parse_override
from tdc_hil.errors import UserError
from tdc_hil.laws import Measurement, make_law
from tdc_hil.logs import ticks
from tdc_hil.logs.metrics import error_metrics, percentiles_us
from tdc_hil.logs.reader import RunLog, read_log
from tdc_hil.wire.ports import parse_bus_spec


def replay_offline(path: str, controller: str | None = None, overrides: list[str] | None = None) -> dict[str, Any]:
    log = read_log(path, frames=False)
    name = controller or log.controller
    if name not in CONTROLLER_NAMES:
        raise UserError(f"--controller: unknown controller {name!r} (known: {', '.join(CONTROLLER_NAMES)})")
    raw = log.config
    parsed = [parse_override(o) for o in (overrides or [])]
    exp = experiment_from_dict(apply_overrides(raw, parsed, (name,)), f"{path} (recorded config"
                               f"{' with --set' if parsed else ''})")
    law = make_law(name, exp)
    t, stale = log.column(ticks.TIME), log.column(ticks.STALE)
    theta, recorded = log.positions(), log.torques()
    out = np.empty_like(recorded)
    if log.layout.joints == 1:  # what the loop's MeasurementSource gave the law: floats, tau_s about the joint
        tau_s = log.column(ticks.INTERACTION)
        for k in range(len(t)):
            out[k] = law.step(Measurement(float(t[k]), float(theta[k]), float(tau_s[k]), bool(stale[k])))
    else:                       # arrays, and the end-effector force in the base frame
        force = np.column_stack([log.column(name) for name in ticks.FORCE])
        for k in range(len(t)):
            out[k] = law.step(Measurement(float(t[k]), theta[k].copy(), 0.0, bool(stale[k]), force[k].copy()))
    n = len(t)
    diff = np.abs(out - recorded)
    same_law = name == log.controller and not parsed
    result: dict[str, Any] = {
        "mcap": path,
        "recorded_controller": log.controller,
        "controller": name,
        "overrides": list(overrides or []),
        "ticks": n,
        "max_torque_diff": float(diff.max()) if n else 0.0,
        "rms_torque_diff": float(np.sqrt(np.mean(diff**2))) if n else 0.0,
        "rms_torque_nm": float(np.sqrt(np.mean(out**2))) if n else 0.0,
        "recorded_rms_torque_nm": float(np.sqrt(np.mean(recorded**2))) if n else 0.0,
        "bit_identical": bool(n and np.array_equal(out, recorded)),
        "same_law_and_gains": same_law,
        "truncated": log.truncated,
    }
    # what the law's reference would have been tracked with the same (recorded) positions
    result["recorded_error"] = error_metrics(log.column(ticks.ERROR))
    return result


def replay_to_bus(path: str, bus_text: str, *, speed: float = 1.0, loop: bool = False, direction: str = "both",
                  allow_hardware: bool = False, stop_requested: Callable[[], bool] = lambda: False,
                  max_loops: int | None = None) -> dict[str, Any]:
    from tdc_hil.wire.ports import open_bus

    if speed <= 0 or not math.isfinite(speed):
        raise UserError(f"--speed must be a positive number, got {speed}")
    if direction not in ("tx", "rx", "both"):
        raise UserError(f"--direction must be tx, rx or both, got {direction!r}")
    spec = parse_bus_spec(bus_text)
    if spec.embedded:
        raise UserError("replay needs --bus (or --offline)")
    if not spec.is_virtual and not allow_hardware:
        raise UserError(f"bus {spec} is a hardware interface: replaying recorded torque commands onto a real "
                        "machine must be deliberate; add --allow-hardware")
    log: RunLog = read_log(path, frames=True)
    # our port sends classic 11-bit data frames only
    frames = sorted((f for f in log.frames if (direction == "both" or f["direction"] == direction)
                     and not (f["is_extended"] or f["is_rtr"] or f["is_error"])), key=lambda f: f["ts_ns"])
    if not frames:
        raise UserError(f"{path}: no {'' if direction == 'both' else direction + ' '}frames to replay")
    t0 = frames[0]["ts_ns"]
    offsets = [(f["ts_ns"] - t0) / 1e9 / speed for f in frames]
    items = [(f["id"], bytes(f["data"])) for f in frames]
    port = open_bus(spec)
    lateness: list[float] = []
    sent = loops = 0
    try:
        while True:
            start = time.perf_counter() + 0.005
            for (fid, data), off in zip(items, offsets, strict=True):
                deadline = start + off
                now = time.perf_counter()
                if deadline - now > 0.0005:
                    time.sleep(deadline - now - 0.0003)
                while time.perf_counter() < deadline:
                    pass
                lateness.append(time.perf_counter() - deadline)
                port.send(fid, data)
                sent += 1
                if stop_requested():
                    break
            loops += 1
            if not loop or stop_requested() or (max_loops is not None and loops >= max_loops):
                break
    finally:
        port.close()
    return {"mcap": path, "bus": str(spec), "direction": direction, "speed": speed, "frames_sent": sent,
            "loops": loops, "lateness_us": percentiles_us(lateness),
            "duration_s": round(offsets[-1] if offsets else 0.0, 6)}
