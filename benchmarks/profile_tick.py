"""Where an embedded lockstep tick goes: ``python -m benchmarks.profile_tick [--seconds 60] [-e EXPERIMENT] ...``.

Runs one embedded lockstep run (no log) of the section 4 experiment, or of ``-e EXPERIMENT`` with
``--set KEY=VALUE`` overrides and ``--controller NAME`` (default tdcivf), under py-spy (``pip install
-e '.[profile]'``) at 2 kHz and prints the share of the loop's samples per function, innermost
(self time) and inclusive, and the same share summed by part: the law, the plant, the codec, the
embedded link, the bus-load meter, and the rest (the drive's protocol, the reply tracker, the loop).
Then one run under cProfile (deterministic) for the Python calls per tick, a count cProfile's own
cost cannot change. The speed itself is ``python -m benchmarks.compare_trees`` (two trees, one sitting).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import re
import sys
from collections import Counter
from pathlib import Path

from benchmarks.spy import ROOT, SpyError, print_shares, record

LOOP = "run (tdc_hil/loop/controller.py"
S4 = "configs/experiments/paper_s4.yaml"
PARTS = (  # (part, files whose functions it is); first match wins
    ("law", ("tdc_hil/laws/",)),
    ("plant", ("firmware_sim/plant.py", "firmware_sim/friction.py", "firmware_sim/links.py")),
    ("codec", ("tdc_hil/wire/frames.py",)),
    ("embedded link", ("tdc_hil/wire/embedded.py",)),
    ("bus-load meter", ("tdc_hil/wire/busload.py", "numpy/")),
)
FRAME = re.compile(r"(?P<name>.*) \((?P<file>[^:]*):\d+\)$")


def part_of(frame: str) -> str:
    m = FRAME.match(frame)
    file = m.group("file") if m else frame
    for part, files in PARTS:
        if any(f in file for f in files):
            return part
    return "the rest (drive protocol, reply tracker, loop, sensors)"


def short(frame: str) -> str:
    m = FRAME.match(frame)
    return f"{m.group('name')} ({Path(m.group('file')).name})" if m else frame


def sampled(seconds: float, controller: str, experiment: str = S4, sets: tuple[str, ...] = ()) -> int:
    command = ["run", "-e", experiment, "-c", controller, "--mode", "lockstep", "--no-log",
               "--set", f"experiment.duration={seconds}", *(a for s in sets for a in ("--set", s))]
    leaf: Counter[str] = Counter()
    inclusive: Counter[str] = Counter()
    total = 0
    try:
        for stack, n in record(command, 2000):
            if LOOP not in stack:
                continue   # the loop's samples only (not start-up, bring-up or the summary)
            frames = stack.split(";")
            below = next(i for i, frame in enumerate(frames) if LOOP in frame)   # the loop and what it calls
            total += n
            leaf[frames[-1]] += n
            for name in {short(frame) for frame in frames[below + 1:]}:
                inclusive[name] += n
    except SpyError as exc:
        print(exc, file=sys.stderr)
        return exc.status
    if not total:
        print("no samples in the loop", file=sys.stderr)
        return 1
    parts: Counter[str] = Counter()
    functions: Counter[str] = Counter()
    for frame, count in leaf.items():   # (py-spy names a frame by its line: summed by function here)
        parts[part_of(frame)] += count
        functions[short(frame)] += count
    print_shares(f"{total} samples of the loop at 2 kHz over a {seconds:g} s embedded lockstep {controller} run "
                 f"of {Path(experiment).name}{' with ' + ', '.join(sets) if sets else ''}:", parts, total)
    print_shares("self time:", functions, total, 25)
    print_shares("inclusive (below the loop's own frame):", inclusive, total, 20)
    return 0


def calls_per_tick(seconds: float, controller: str, experiment: str = S4, sets: tuple[str, ...] = ()) -> None:
    from tdc_hil.api import load_experiment
    from tdc_hil.loop.bench import run_one
    from tdc_hil.wire.ports import parse_bus_spec

    exp = load_experiment(ROOT / experiment, [f"experiment.duration={seconds}", *sets], controller)
    profiler = cProfile.Profile()
    profiler.enable()
    result, _ = run_one(exp, controller, parse_bus_spec(None), "lockstep")
    profiler.disable()
    stats = pstats.Stats(profiler).stats  # type: ignore[attr-defined]
    ticks = max(result.ticks, 1)
    per_tick = [(calls / ticks, f"{Path(file).name}:{name}") for (file, _, name), (_, calls, *_rest) in stats.items()
                if calls >= ticks * 0.9]
    python = [(n, name) for n, name in per_tick if not name.startswith("~")]
    print(f"Python calls per tick (cProfile, {result.ticks} ticks): {sum(n for n, _ in python):.1f}; "
          f"builtin calls per tick: {sum(n for n, name in per_tick if name.startswith('~')):.1f}")
    for n, name in sorted(python, reverse=True):
        print(f"  {n:5.2f}  {name}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.profile_tick", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds of the sampled run")
    ap.add_argument("--controller", default="tdcivf")
    ap.add_argument("-e", "--experiment", default=S4, help="the experiment file (default: the section 4 one)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="an override, as tdc-hil run's")
    args = ap.parse_args(argv)
    sets = tuple(args.set)
    status = sampled(args.seconds, args.controller, args.experiment, sets)
    calls_per_tick(min(args.seconds, 5.0), args.controller, args.experiment, sets)
    return status


if __name__ == "__main__":
    sys.exit(main())
