"""A custom sweep in a plain loop: TDCIVF's Gamma (eq. 24) from 0 to 200 1/s (the chapter used 50), each run in memory (no
log), its errors in a table. The same as an experiment's ``sweep:`` section, when you want the loop.

    python examples/gamma_sweep.py
"""

import argparse
from pathlib import Path

import tdc_hil

CONFIGS = Path(__file__).resolve().parent.parent / "configs"     # the repository's

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--gammas", default="0,12.5,25,50,100,200", help="comma-separated Gamma values (1/s)")
args = parser.parse_args()

print(f"{'gamma':>6s} {'max |e| (rad)':>14s} {'mean |e| (rad)':>15s} {'rms e (rad)':>12s}")
for gamma in (float(g) for g in args.gammas.split(",")):
    exp = tdc_hil.load_experiment(CONFIGS / "experiments/paper_s4.yaml", [f"controller.gamma={gamma}"], "tdcivf")
    result = tdc_hil.run(exp, "tdcivf", log=False).raise_for_fault()["tdcivf"]
    print(f"{gamma:6g} {result.tracking.max:14.6f} {result.tracking.mean:15.6f} {result.tracking.rms:12.6f}")
