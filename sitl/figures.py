"""`quadswarm figures`: PNG plots of the chapter 3 and 4 experiments (figures 3.3-3.8, 4.4-4.6)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from quadswarm.cli import Parser

from .experiments import linear_closed_loop, nonlinear_step, open_loop_sinusoid
from .airframe import LINEAR_TILT_LIMIT


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path) -> Path:
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def open_loop_figure(out: Path, ratio: float) -> Path:
    plt = _pyplot()
    run = open_loop_sinusoid(ratio=ratio)
    t, nl, lin = run["t"], run["nonlinear"], run["linear"]
    tilt = np.maximum(np.abs(nl[:, 6]), np.abs(nl[:, 8]))
    edge = t[np.argmax(tilt >= LINEAR_TILT_LIMIT)] if (tilt >= LINEAR_TILT_LIMIT).any() else t[-1]
    fig, axes = plt.subplots(3, 1, figsize=(9, 10), sharex=True)
    panels = (("roll, pitch (deg)", (6, 8), ("phi", "theta"), math.degrees(1)),
              ("body rates (deg/s)", (7, 9, 11), ("p", "q", "r"), math.degrees(1)),
              ("body velocity (m/s)", (1, 3, 5), ("u", "v", "w"), 1.0))
    for ax, (label, cols, names, k) in zip(axes, panels):
        for c, n in zip(cols, names):
            (line,) = ax.plot(t, nl[:, c] * k, label=f"{n} nonlinear")
            ax.plot(t, lin[:, c] * k, "--", color=line.get_color(), label=f"{n} linear")
        ax.axvspan(edge, t[-1], color="0.9", label="|angle| > 12 deg")
        ax.set_ylabel(label)
        ax.legend(fontsize=7, ncol=2)
    axes[0].set_title(f"Open loop, eq 3.14 rotor input (p = {ratio:g}): linear vs nonlinear (figs 3.3-3.8)")
    axes[-1].set_xlabel("t (s)")
    return _save(plt, fig, out / "fig3_open_loop.png")


def linear_figure(out: Path) -> Path:
    plt = _pyplot()
    run = linear_closed_loop(ref_ned=(3.0, 4.0, -5.0))
    fig = plt.figure(figsize=(12, 5))
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(run["t"], run["x"], label="x")
    ax.plot(run["t"], run["y"], label="y")
    ax.plot(run["t"], -run["z"], label="altitude (-z)")
    ax.set(xlabel="t (s)", ylabel="m", title="Linear model under LQR, step to (3, 4, 5 m) (fig 4.4)")
    ax.legend()
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    ax3.plot(run["x"], run["y"], -run["z"])
    ax3.set(xlabel="x (m)", ylabel="y (m)", zlabel="altitude (m)", title="in space (fig 4.5)")
    return _save(plt, fig, out / "fig4_linear_step.png")


def nonlinear_figure(out: Path) -> Path:
    plt = _pyplot()
    run = nonlinear_step()
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9, 8), sharex=True)
    ax.plot(run["t"], run["x"], label="x")
    ax.plot(run["t"], run["y"], label="y")
    ax.plot(run["t"], -run["z"], label="altitude (-z)")
    ax.set(ylabel="m", title="Nonlinear model under LQR: climb to 3 m, step to (1, 2) at 5 s (fig 4.6)")
    ax.legend()
    ax2.plot(run["t"], np.degrees(run["tilt"]), label="tilt (deg)")
    ax2.plot(run["t"], run["volts"], lw=0.7)
    ax2.set(xlabel="t (s)", ylabel="tilt (deg) / motor volts (V)")
    ax2.legend()
    return _save(plt, fig, out / "fig4_nonlinear_step.png")


def main(argv: list[str]) -> int:
    parser = Parser(prog="quadswarm figures", description=__doc__)
    parser.add_argument("--out-dir", default="out/figures", help="folder for the PNGs (default out/figures)")
    parser.add_argument("--ratio", type=float, default=1e-3,
                        help="eq 3.14's p: rotor-speed swing as a fraction of hover (default 0.001)")
    args = parser.parse_args(argv)
    if not (0.0 < args.ratio < 0.5):
        parser.error("--ratio must be in (0, 0.5)")
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for path in (open_loop_figure(out, args.ratio), linear_figure(out), nonlinear_figure(out)):
        print(f"wrote {path}")
    return 0
