#!/usr/bin/env python3
"""Pareto plots of a sweep (matplotlib, Agg backend).

usage: plot_sweep.py DIR   -- DIR holds results.csv (mabdi-bench merge). Writes DIR/pareto.png:
  one row per run (its repetitions together), map MB against F-score at the first tau and method
  frame median ms against F-score, one point per cell configuration (the median over its
  repetitions), the Pareto front (less map or time, more F-score) drawn as a step line.
Without any F-score (quality off) it writes nothing and says so. Written under a temporary name and
renamed into place.
"""
import csv
import os
import re
import sys
from collections import defaultdict
from statistics import median

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def without_rep(name):
    name = re.sub(r",rep=\d+(?=,|$)", "", name)
    name = re.sub(r"\+rep=\d+,", "+", name)
    return re.sub(r"\+rep=\d+$", "", name)


def num(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def front(points):
    """Indices of the points no other point beats (x lower or equal, y higher or equal, one strictly)."""
    keep = []
    for i, (x, y, _) in enumerate(points):
        if not any((x2 <= x and y2 >= y) and (x2 < x or y2 > y) for j, (x2, y2, _) in enumerate(points) if j != i):
            keep.append(i)
    return sorted(keep, key=lambda i: points[i][0])


def main():
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    d = sys.argv[1]
    path = os.path.join(d, "results.csv")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    fcol = next((c for c in (rows[0].keys() if rows else []) if c.startswith("fscore_")), None)
    groups = defaultdict(lambda: defaultdict(list))  # run group -> label -> rows
    for r in rows:
        if r["status"] != "ok" or fcol is None or num(r.get(fcol)) is None:
            continue
        groups[without_rep(r["run"])][r["label"]].append(r)
    if not groups:
        print(f"plot_sweep: {path}: no finished cell with an F-score (quality off?); no Pareto plot", file=sys.stderr)
        return 0
    runs = list(groups.keys())
    fig, axes = plt.subplots(len(runs), 2, figsize=(12, 4.2 * len(runs)), squeeze=False)
    for row, run in enumerate(runs):
        for col, (xcol, xlabel) in enumerate((("map_mb", "map MB"), ("frame_ms_median", "frame median ms"))):
            ax = axes[row][col]
            pts = []
            for label, rs in groups[run].items():
                xs = [num(r[xcol]) for r in rs if num(r[xcol]) is not None]
                ys = [num(r[fcol]) for r in rs]
                if xs:
                    pts.append((median(xs), median(ys), f"{label} (n={len(rs)})"))
            for x, y, name in pts:
                ax.scatter([x], [y], s=30)
                ax.annotate(name, (x, y), textcoords="offset points", xytext=(4, 3), fontsize=7)
            idx = front(pts)
            if len(idx) > 1:
                ax.step([pts[i][0] for i in idx], [pts[i][1] for i in idx], where="post", color="grey", linestyle="--",
                        linewidth=1, label="Pareto front")
                ax.legend(fontsize=7, loc="best")
            ax.set_xscale("log")
            ax.set_xlabel(xlabel + " (log)")
            ax.set_ylabel(fcol.replace("_", " at ").replace("fscore", "F-score"))
            ax.set_title(f"{run}: {xlabel} against F-score", fontsize=9)
            ax.grid(True, alpha=0.3)
    fig.tight_layout()
    out = os.path.join(d, "pareto.png")
    tmp = f"{out}.{os.getpid()}.tmp.png"
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
