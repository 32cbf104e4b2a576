"""Read a TDCIVF log into a pandas DataFrame and plot the tracking error against the law's own terms
(time-delay estimate, eq. 6; the ideal-velocity-feedback torque, eq. 22; the injection torque).

    python examples/dataframe_terms.py --out /tmp/df            # runs TDCIVF for a log first
    python examples/dataframe_terms.py --log logs/<run>.mcap    # or reads one you have
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import tdc_hil  # noqa: E402

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--log", help="a TDCIVF run's MCAP log (default: run one)")
parser.add_argument("--out", default="logs", help="directory for the run's log and the figure")
args = parser.parse_args()

path = args.log or tdc_hil.run(None, "tdcivf", out=args.out).raise_for_fault()["tdcivf"].mcap
log = tdc_hil.open_log(path, frames=False)
df = log.to_dataframe()                                    # indexed by time t, one column per tick field
terms = ["tde_estimate", "ivf_torque", "injection_torque", "torque"]
print(df[["error", *terms]].describe().loc[["mean", "std", "min", "max"]].to_string(float_format="%.5f"))
print("correlation of |error| with |term|:")
print(df[terms].abs().corrwith(df["error"].abs()).to_string(float_format="%.3f"))

fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
top.plot(df.index, df["error"])
top.set(ylabel="error (rad)", title=f"{log.controller}: {Path(path).name}")
df[terms].plot(ax=bottom)
bottom.set(xlabel="time (s)", ylabel="torque (Nm)")
figure = Path(args.out) / "tdcivf_terms.png"
fig.savefig(figure, dpi=100)
print(f"wrote {figure}")
