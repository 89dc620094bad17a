"""`quadswarm plot run.csv`: the thesis's figures from a --record CSV.

Writes (into --out-dir, default next to the CSV, names prefixed by the CSV's stem):
  *_paths3d.png  3-D paths of every vehicle (altitude up, as the thesis plots z)
  *_xy.png       the X-Y view (north up is x; the thesis's x axis is north)
  *_R.png        R_i(t), follower-to-leader distances (figures 6.25-6.30)
  *_d.png        d_ij(t), follower-to-follower distances (figures 6.31-6.36)
"""
from __future__ import annotations

import os
import re

import numpy as np

from .record import read_csv


def _mpl():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_run(csv_path: str, out_dir: str | None = None, title: str = "") -> list[str]:
    cols = read_csv(csv_path)
    if "t" not in cols or cols["t"].size == 0:
        raise ValueError(f"{csv_path}: no rows")
    plt = _mpl()
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3-D projection)
    out_dir = out_dir or os.path.dirname(os.path.abspath(csv_path))
    os.makedirs(out_dir, exist_ok=True)
    stem = os.path.splitext(os.path.basename(csv_path))[0]
    t = cols["t"]
    sysids = sorted({int(m.group(1)) for k in cols for m in [re.match(r"v(\d+)_n$", k)] if m})
    leader = int(np.nanmedian(cols["leader"])) if "leader" in cols else (sysids[0] if sysids else None)
    fol = sorted({int(k[2:]) for k in cols if re.match(r"R_\d+$", k)})
    label = {s: ("leader" if s == leader else f"F{fol.index(s) + 1}" if s in fol else f"v{s}") for s in sysids}
    files = []

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(111, projection="3d")
    for s in sysids:
        n, e, d = cols[f"v{s}_n"], cols[f"v{s}_e"], cols[f"v{s}_d"]
        ax.plot(n, e, -d, label=label[s], lw=2 if s == leader else 1)
        ok = np.flatnonzero(~np.isnan(n))
        if ok.size:
            ax.scatter([n[ok[0]]], [e[ok[0]]], [-d[ok[0]]], marker="o", s=15)
            ax.scatter([n[ok[-1]]], [e[ok[-1]]], [-d[ok[-1]]], marker="^", s=25)
    ax.set_xlabel("x (north), m")
    ax.set_ylabel("y (east), m")
    ax.set_zlabel("altitude, m")
    ax.set_title(f"{title} 3-D paths".strip())
    ax.legend(fontsize=8)
    files.append(os.path.join(out_dir, f"{stem}_paths3d.png"))
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 5))
    for s in sysids:
        ax.plot(cols[f"v{s}_n"], cols[f"v{s}_e"], label=label[s], lw=2 if s == leader else 1)
    ax.set_xlabel("x (north), m")
    ax.set_ylabel("y (east), m")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{title} X-Y view".strip())
    ax.legend(fontsize=8)
    files.append(os.path.join(out_dir, f"{stem}_xy.png"))
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4))
    for s in fol:
        ax.plot(t, cols[f"R_{s}"], label=f"R_{fol.index(s) + 1} (sysid {s})")
    ax.set_xlabel("t, s (sim, from the formation start)")
    ax.set_ylabel("R_i, m")
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{title} follower-to-leader distances".strip())
    ax.legend(fontsize=8)
    files.append(os.path.join(out_dir, f"{stem}_R.png"))
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4))
    pair_cols = [k for k in cols if re.match(r"d_\d+_\d+$", k)]
    for k in pair_cols:
        a, b = (int(x) for x in k.split("_")[1:])
        ax.plot(t, cols[k], label=f"d_{fol.index(a) + 1},{fol.index(b) + 1}")
    if not pair_cols and "d_min" in cols:
        ax.plot(t, cols["d_min"], label="d_min")
    ax.set_xlabel("t, s (sim, from the formation start)")
    ax.set_ylabel("d_ij, m")
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{title} follower-to-follower distances".strip())
    ax.legend(fontsize=8)
    files.append(os.path.join(out_dir, f"{stem}_d.png"))
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    return files


def plot_compare(csv_by_method: dict, out_dir: str) -> list[str]:
    """Figures 6.25-6.36: each follower's R_i(t) and each pair's d_ij(t), one panel each, both methods."""
    plt = _mpl()
    os.makedirs(out_dir, exist_ok=True)
    runs = {m: read_csv(p) for m, p in csv_by_method.items()}
    files = []
    for what, ylabel, fname in (("R", "R_i, m", "compare_R.png"), ("d", "d_ij, m", "compare_d.png")):
        keys = None
        for cols in runs.values():
            k = sorted(c for c in cols if re.match(rf"{what}_\d+(_\d+)?$", c))
            keys = k if keys is None else [x for x in keys if x in k]
        if not keys:
            continue
        fig, axes = plt.subplots(len(keys), 1, figsize=(7, 2.4 * len(keys)), sharex=True, squeeze=False)
        for ax, key in zip(axes[:, 0], keys):
            for m, cols in runs.items():
                fol = sorted({int(c[2:]) for c in cols if re.match(r"R_\d+$", c)})
                ids = [int(x) for x in key.split("_")[1:]]
                name = ",".join(str(fol.index(i) + 1) for i in ids)
                ax.plot(cols["t"], cols[key], label=f"{m}")
                ax.set_ylabel(f"{what}_{name}, m")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
        axes[-1, 0].set_xlabel("t, s (sim, from the formation start)")
        fig.suptitle(f"{ylabel.split(',')[0]} with the two methods")
        fig.tight_layout()
        files.append(os.path.join(out_dir, fname))
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)
    return files


def main(argv=None) -> int:
    from quadswarm.cli import Parser, usage_error
    p = Parser(prog="quadswarm plot", description="Draw the thesis's figures from a `quadswarm gcs --record` CSV.")
    p.add_argument("csv", help="run CSV")
    p.add_argument("--out-dir", default=None, help="directory for the PNGs (default: next to the CSV)")
    p.add_argument("--title", default="")
    try:
        a = p.parse_args(argv)
    except SystemExit as exc:          # --help (0) or a flag error already printed (2)
        return int(exc.code or 0)
    try:
        files = plot_run(a.csv, a.out_dir, a.title)
    except (OSError, ValueError, KeyError, StopIteration) as exc:
        return usage_error(p.prog, f"cannot plot {a.csv}: {exc}")
    for f in files:
        print(f)
    return 0
