"""The odometry pose covariance of a 6-minute simulated drive against the Monte Carlo spread.

``python experiments/covariance_plot.py [--runs N] [--seconds S] [--png OUT] [--json OUT]`` drives
the commanded drive of ``guidenav.eval.odometry_spread`` with N simulated robots, propagates the
bag writer's covariance along one of them, and plots the predicted sigma of x, y, the position
(x and y together) and yaw against the root mean square of the runs' odometry errors over time
(default docs/img/odometry_covariance.png), with the data as JSON (default
/tmp/wt35b/out/odometry_covariance.json). About a minute on one core for 200 runs.
"""

from __future__ import annotations

import argparse
import io
import json
import sys

import numpy as np

from guidenav.eval.odometry_spread import RECORD_DT_S, Spread, odometry_spread
from guidenav.output_paths import OutputFile, add_force_flag, claim_for_script
from guidenav.provenance import write_json

EVERY_S = 1.0  # the JSON keeps one sample a second


def position(values: np.ndarray) -> np.ndarray:
    """sigma (or RMS) of the position, x and y together."""
    return np.hypot(values[:, 0], values[:, 1])


def ratios(spread: Spread, after_s: float = 30.0) -> dict[str, list[float]]:
    """(lowest, highest) predicted over empirical, per axis, from ``after_s`` on."""
    keep = spread.t_s >= after_s
    predicted, empirical = spread.predicted_std[keep], spread.empirical_rms[keep]
    columns = {
        "x": predicted[:, 0] / empirical[:, 0],
        "y": predicted[:, 1] / empirical[:, 1],
        "position": position(predicted) / position(empirical),
        "yaw": predicted[:, 2] / empirical[:, 2],
    }
    return {name: [round(float(r.min()), 3), round(float(r.max()), 3)] for name, r in columns.items()}


def plot(spread: Spread, png: OutputFile | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = spread.t_s / 60.0
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8))
    panels = (
        ("x (m)", spread.predicted_std[:, 0], spread.empirical_rms[:, 0]),
        ("y (m)", spread.predicted_std[:, 1], spread.empirical_rms[:, 1]),
        ("position, x and y (m)", position(spread.predicted_std), position(spread.empirical_rms)),
        ("yaw (rad)", spread.predicted_std[:, 2], spread.empirical_rms[:, 2]),
    )
    for ax, (label, predicted, empirical) in zip(axes, panels, strict=True):
        ax.plot(t, empirical, color="0.5", lw=2.5, label=f"Monte Carlo RMS ({spread.runs} runs)")
        ax.plot(t, predicted, color="C0", lw=1.2, label="propagated sigma (bag writer)")
        ax.set_xlabel("time (min)")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper left")
    fig.suptitle(
        f"Odometry error over a {spread.t_s[-1] / 60:.0f}-minute simulated drive "
        f"({spread.travelled_m[-1]:.0f} m, curves, turns and stops)"
    )
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    if png is not None:
        png.write_bytes(buffer.getvalue())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="experiments/covariance_plot.py", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--runs", type=int, default=200, help="simulated robots")
    parser.add_argument("--seconds", type=float, default=360.0, help="length of the drive")
    parser.add_argument("--png", default="docs/img/odometry_covariance.png", help="the plot")
    parser.add_argument("--json", default="/tmp/wt35b/out/odometry_covariance.json", help="the data")
    add_force_flag(parser)
    args = parser.parse_args(argv)
    png = claim_for_script(parser.prog, args.png, "--png", force=args.force)
    out = claim_for_script(parser.prog, args.json, "--json", force=args.force)
    spread = odometry_spread(args.seconds, args.runs)
    plot(spread, png)
    step = max(1, round(EVERY_S / RECORD_DT_S))
    pick = slice(step - 1, None, step)
    payload = {
        "what": "odometry error of the simulator's robots over one commanded drive: the RMS over the runs "
        "against the sigma the bag writer propagates (experiments/covariance_plot.py)",
        "runs": spread.runs,
        "seconds": args.seconds,
        "ratio_predicted_over_empirical_after_30_s": ratios(spread),
        "t_s": np.round(spread.t_s[pick], 2).tolist(),
        "travelled_m": np.round(spread.travelled_m[pick], 2).tolist(),
        "predicted_std": {
            k: np.round(spread.predicted_std[pick, i], 4).tolist() for i, k in enumerate(("x", "y", "yaw"))
        },
        "empirical_rms": {
            k: np.round(spread.empirical_rms[pick, i], 4).tolist() for i, k in enumerate(("x", "y", "yaw"))
        },
    }
    write_json(out, payload)
    print(json.dumps(payload["ratio_predicted_over_empirical_after_30_s"]))
    predicted, empirical = position(spread.predicted_std)[-1], position(spread.empirical_rms)[-1]
    print(
        f"after {spread.t_s[-1]:.0f} s ({spread.travelled_m[-1]:.0f} m): position sigma {predicted:.2f} m "
        f"predicted, {empirical:.2f} m RMS; yaw {spread.predicted_std[-1, 2]:.3f} rad predicted, "
        f"{spread.empirical_rms[-1, 2]:.3f} rad RMS"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
