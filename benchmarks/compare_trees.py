"""Lockstep throughput of two checkouts, interleaved: ``python -m benchmarks.compare_trees OLD NEW``.

``OLD`` and ``NEW`` are directories holding a checkout each (``git worktree add --detach /tmp/old
COMMIT``, with ``.venv`` a link to this project's). Each round runs one embedded lockstep TDCIVF run
of the section 4 experiment (``--no-log``) in each tree, with that tree's own CLI, the order
alternating from round to round so both sides meet the shared host's noise alike; then the median
and best rate and the controller's CPU per tick of each. A speed claim between two commits is made
with this, in one sitting (``--rounds``, ``--seconds``). ``--old-env``/``--new-env KEY=VALUE`` set the
environment of one side (one tree twice, pure Python against compiled: ``. . --old-env
TDC_HIL_NATIVE=0``); each side's hot path (compiled or pure, and why) is printed with its figures.
Not part of ``make test``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path


def python_of(tree: Path) -> str:
    python = tree / ".venv" / "bin" / "python"
    return str(python if python.exists() else sys.executable)


def environment(tree: Path, extra: list[str]) -> dict[str, str]:
    return {"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin", **dict(kv.split("=", 1) for kv in extra)}


def hot_path(tree: Path, extra: list[str]) -> str:
    """What the tree's tick runs as (a tree older than tdc_hil.host.native: pure Python)."""
    code = "from tdc_hil.host import native; print(native.status().describe())"
    proc = subprocess.run([python_of(tree), "-c", code], cwd=tree, capture_output=True, text=True,
                          env=environment(tree, extra))
    return proc.stdout.strip() if proc.returncode == 0 else "pure Python (no tdc_hil.host.native)"


def one_run(tree: Path, seconds: float, extra: list[str]) -> tuple[float, float]:
    """(ticks per second, controller CPU µs per tick) of one run in ``tree``."""
    cmd = [python_of(tree), "-m", "tdc_hil", "run",
           "-e", "configs/experiments/paper_s4.yaml", "-c", "tdcivf", "--mode", "lockstep", "--no-log",
           "--set", f"experiment.duration={seconds}", "--json"]
    proc = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, env=environment(tree, extra))
    if proc.returncode != 0:
        raise SystemExit(f"compare_trees: the run in {tree} failed: {proc.stderr.strip().splitlines()[-1:]}")
    timing = json.loads(proc.stdout)["runs"][0]["timing"]
    return float(timing["rate_hz"]), float(timing["cpu_us_per_tick"]["controller"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.compare_trees", description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated seconds per run")
    ap.add_argument("--old-env", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--new-env", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    trees = {"old": args.old.resolve(), "new": args.new.resolve()}
    envs = {"old": args.old_env, "new": args.new_env}
    hot = {name: hot_path(tree, envs[name]) for name, tree in trees.items()}
    runs: dict[str, list[tuple[float, float]]] = {name: [] for name in trees}
    for r in range(args.rounds):
        order = list(trees.items()) if r % 2 == 0 else list(trees.items())[::-1]
        for name, tree in order:
            runs[name].append(one_run(tree, args.seconds, envs[name]))
    result = {}
    for name, tree in trees.items():
        rates = [x[0] for x in runs[name]]
        cpus = [x[1] for x in runs[name]]
        result[name] = {"tree": str(tree), "env": envs[name], "hot_path": hot[name], "rate_median": statistics.median(rates), "rate_max": max(rates),
                        "cpu_us_median": statistics.median(cpus), "cpu_us_min": min(cpus), "rates": rates, "cpu_us": cpus}
        print(f"{name} ({tree}{''.join(' ' + kv for kv in envs[name])}; {hot[name]}): {statistics.median(rates):.0f} ticks/s median, {max(rates):.0f} best; "
              f"controller CPU {statistics.median(cpus):.2f} µs per tick median, {min(cpus):.2f} best "
              f"({args.rounds} runs of {args.seconds:g} s)")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
