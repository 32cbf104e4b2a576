"""The chapter's section 4 comparison (Fig. 12) from Python: PID, AFC and TDCIVF on the embedded bench,
their tracking errors printed and plotted.

    python examples/section4_comparison.py --out /tmp/s4
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import tdc_hil  # noqa: E402

CONFIGS = Path(__file__).resolve().parent.parent / "configs"     # the repository's

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", default="logs", help="directory for the MCAP logs and the figure")
args = parser.parse_args()

runs = tdc_hil.run(CONFIGS / "experiments/paper_s4.yaml", ["pid", "afc", "tdcivf"], out=args.out).raise_for_fault()
fig, ax = plt.subplots(figsize=(8, 4))
for result in runs.results:
    print(f"{result.controller:7s} max |e| {result.tracking.max:.6f} rad   rms {result.tracking.rms:.6f} rad")
    ticks = tdc_hil.open_log(result.mcap, frames=False).ticks
    ax.plot(ticks["t"], ticks["error"], label=result.controller.upper())
ax.set(xlabel="time (s)", ylabel="tracking error (rad)", title="Section 4 (Fig. 12): tracking error")
ax.legend()
figure = Path(args.out) / "section4_error.png"
fig.savefig(figure, dpi=100)
print(f"wrote {figure}")
