"""Plain-text tables for the terminal."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from tdc_hil.logs.metrics import tracking
from tdc_hil.loop.controller import RunResult


def _fmt(v: Any, spec: str = ".6f") -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    cells = [[str(h) for h in headers]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = []
    for j, r in enumerate(cells):
        lines.append("  ".join(c.rjust(w) if j and i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))))
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def run_table(results: Sequence[RunResult]) -> str:
    headers = ["controller", "max|e|", "mean|e|", "rms e", "ticks", "rate Hz",
               "late p99 us", "rtt p50 us", "rtt p99 us", "lost", "bus %"]
    rows = []
    for r in results:
        t = r.timing
        mx, mean, rms, unit = tracking(r.metrics)
        rows.append([r.controller, f"{_fmt(mx)} {unit}", f"{_fmt(mean)} {unit}", f"{_fmt(rms)} {unit}", r.ticks,
                     _fmt(t["rate_hz"], ".1f"),
                     _fmt(t["lateness_us"]["p99"], ".1f"), _fmt(t["rtt_us"]["p50"], ".1f"),
                     _fmt(t["rtt_us"]["p99"], ".1f"), t["lost_replies"], _fmt(r.bus_load_pct, ".2f")])
    out = table(headers, rows)
    logs = [f"  {r.controller}: {r.mcap}" for r in results if r.mcap]
    if logs:
        out += "\nlogs:\n" + "\n".join(logs)
    return out
