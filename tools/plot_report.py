#!/usr/bin/env python3
"""Draw the plots of mabdi-bench reports (matplotlib, Agg backend).

usage: plot_report.py DIR   -- DIR is a run folder (DIR/report.json) or a suite folder
                               (DIR/*/report.json). Each run folder receives:
  mesh_progression.png  faces of the global map against frame, all methods, events marked
  map_memory.png        map memory (MB) against frame
  frame_time.png        method time per frame (ms, log scale) against frame
  stale_faces.png       stale faces against frame (when the report has them)
  dynamics.png          faces, stale faces and missing surface against frame, events and motion marked
                        (when the report has missing surface)
  crack_pixels.png      MABDI's crack pixels against frame
  layers.png            runs with layers: each method's layers per ray against frame
  quality.png           F-score against frame (when quality was sampled over time)
  accuracy.png          accuracy median and p90 (mm) against frame (the same)
  meshes.png            every method's final mesh, shaded, from the last pose and the overview
  error.png             the same views coloured by the distance to the true surface (simulated runs)
  progression.png       each mesh method's map at four moments of the run, from the overview
Files are written under a temporary name and renamed into place.
"""
import json
import multiprocessing
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def save(fig, path):
    tmp = f"{path}.{os.getpid()}.tmp.png"
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    os.replace(tmp, path)


def series(method, key, scale=1.0):
    xs, ys = [], []
    for f in method.get("frames", []):
        v = f.get(key)
        if v is None:
            continue
        xs.append(f["frame"])
        ys.append(v * scale)
    return xs, ys


def mark_events(ax, report):
    for k in report.get("run", {}).get("events", []) or []:
        ax.axvline(k, color="grey", linestyle="--", linewidth=1)
        ax.annotate("event", (k, ax.get_ylim()[1]), textcoords="offset points", xytext=(3, -12),
                    fontsize=8, color="grey")


def mark_motion(ax, report):
    for m in report.get("run", {}).get("motions", []) or []:
        ax.axvspan(m["first_frame"] - 0.5, m["last_frame"] + 0.5, color="tab:orange", alpha=0.12)


def plot_dynamics(report, out_dir):
    """Three panels over the frames: faces, stale faces, missing surface (m^2); events as dashed
    lines, the frames over which an object moves shaded."""
    methods = report.get("methods", {})
    if not any(series(m, "missing_area_m2")[0] for m in methods.values()):
        return False
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 9), sharex=True)
    panels = [("faces", "faces in the map", 1.0), ("stale_faces", "stale faces (> 2 cm from the scene now)", 1.0),
              ("missing_area_m2", "missing surface (m$^2$)", 1.0)]
    for ax, (key, ylabel, scale) in zip(axes, panels):
        for i, (label, m) in enumerate(methods.items()):
            xs, ys = series(m, key, scale)
            if xs:
                ax.plot(xs, ys, "-o", color="C%d" % (i % 10), markersize=2.5, label=label)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        if key == "stale_faces":
            ax.set_yscale("symlog", linthresh=10)
        mark_motion(ax, report)
        mark_events(ax, report)
    axes[-1].set_xlabel("frame")
    motions = report.get("run", {}).get("motions", []) or []
    note = "; shaded: %s moving" % ", ".join(m["object"] for m in motions) if motions else ""
    axes[0].set_title("%s: faces, stale faces and missing surface%s" % (report["run"]["name"], note), fontsize=9)
    axes[0].legend(fontsize=7)
    save(fig, os.path.join(out_dir, "dynamics.png"))
    return True


def plot_metric(report, out_dir, key, ylabel, title, fname, scale=1.0, logy=False):
    fig, ax = plt.subplots(figsize=(7, 4.2))
    drawn = False
    for label, m in report.get("methods", {}).items():
        xs, ys = series(m, key, scale)
        if not xs:
            continue
        style = "-o" if len(xs) < 80 else "-"
        status = m.get("status", "ok")
        ax.plot(xs, ys, style, markersize=3, label=label + ("" if status == "ok" else " (%s)" % status))
        drawn = True
    if not drawn:
        plt.close(fig)
        return False
    ax.set_xlabel("frame")
    ax.set_ylabel(ylabel)
    if logy:
        ax.set_yscale("log")
    ax.set_title("%s: %s" % (report["run"]["name"], title))
    ax.grid(True, alpha=0.3)
    mark_events(ax, report)
    ax.legend()
    save(fig, os.path.join(out_dir, fname))
    return True


def plot_accuracy(report, out_dir):
    """Accuracy median (solid) and p90 (dashed) in mm against frame, one colour per method."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    drawn = False
    for i, (label, m) in enumerate(report.get("methods", {}).items()):
        colour = "C%d" % (i % 10)
        xs, ys = series(m, "accuracy_median_m", 1000.0)
        if not xs:
            continue
        ax.plot(xs, ys, "-o", color=colour, markersize=3, label=label + " median")
        xs, ys = series(m, "accuracy_p90_m", 1000.0)
        ax.plot(xs, ys, "--", color=colour, label=label + " p90")
        drawn = True
    if not drawn:
        plt.close(fig)
        return False
    ax.set_xlabel("frame")
    ax.set_ylabel("accuracy to the true surface (mm)")
    ax.set_title("%s: accuracy over time" % report["run"]["name"])
    ax.grid(True, alpha=0.3)
    mark_events(ax, report)
    ax.legend(fontsize=7)
    save(fig, os.path.join(out_dir, "accuracy.png"))
    return True


def picture_grid(report, run_dir, rows, fname, title, colour_scale=None):
    """Panels of report["pictures"]["panels"] in a grid: one row per (key, row label), one column
    per method that has them, each titled with the method and its final face count."""
    import numpy as np
    from PIL import Image  # python3-pil, a dependency of Debian's python3-matplotlib
    panels = (report.get("pictures") or {}).get("panels") or {}
    labels = [m for m in report["methods"] if m in panels and any(k in panels[m] for k, _ in rows)]
    if not labels:
        return 0
    fig, axes = plt.subplots(len(rows), len(labels), figsize=(3.4 * len(labels), 2.7 * len(rows)), squeeze=False)
    for c, label in enumerate(labels):
        faces = report["methods"][label]["summary"].get("faces")
        head = "%s\n%s faces" % (label, "{:,}".format(int(faces)) if faces is not None else "-")
        for r, (key, row_label) in enumerate(rows):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            f = panels[label].get(key)
            if f and os.path.exists(os.path.join(run_dir, f)):
                # 8-bit RGB as written: matplotlib's own reader gives floats, which it resamples
                # at twice the cost (a suite's picture grids took 2.3 s a run).
                with Image.open(os.path.join(run_dir, f)) as im:
                    ax.imshow(np.asarray(im.convert("RGB")))
            else:
                ax.text(0.5, 0.5, "no picture", ha="center", va="center", transform=ax.transAxes)
            if r == 0:
                ax.set_title(head, fontsize=9)
            if c == 0:
                ax.set_ylabel(row_label, fontsize=9)
    fig.suptitle("%s: %s" % (report["run"]["name"], title), fontsize=10)
    if colour_scale:
        from matplotlib.colors import LinearSegmentedColormap, Normalize
        cmap = LinearSegmentedColormap.from_list(
            "error", [(a[0], (a[1] / 255.0, a[2] / 255.0, a[3] / 255.0)) for a in colour_scale["anchors"]])
        sm = plt.cm.ScalarMappable(norm=Normalize(0, colour_scale["scale_mm"]), cmap=cmap)
        bar = fig.colorbar(sm, ax=axes.ravel().tolist(), shrink=0.8, extend="max")
        bar.set_label("distance to the true surface (mm)")
    save(fig, os.path.join(run_dir, fname))
    return 1


def plot_pictures(report, run_dir):
    pics = report.get("pictures") or {}
    if not pics.get("enabled") or not pics.get("panels"):
        return 0
    n = picture_grid(report, run_dir, [("last", "last pose"), ("overview", "overview")], "meshes.png",
                     "final meshes, Lambert-shaded")
    if pics.get("error"):
        n += picture_grid(report, run_dir, [("last error", "last pose"), ("overview error", "overview")], "error.png",
                          "distance of each surface point to the true surface", colour_scale=pics["error"])
    events = set(report["run"].get("events") or [])
    frames = pics.get("progression_frames") or []
    rows = []
    for k in frames:
        mark = " (after an event)" if (k - 1) in events or k in events else ""
        rows.append(("frame %d" % k, "frame %d/%d%s" % (k + 1, report["run"]["frames"], mark)))
    if rows:
        # One row per moment, one column per mesh method (the panels exist for mesh methods only).
        n += picture_grid(report, run_dir, rows, "progression.png", "the map at four moments, from the overview")
    return n


def plot_run(run_dir, part):
    """The run's curves (part "curves") or its picture grids ("pictures")."""
    with open(os.path.join(run_dir, "report.json")) as f:
        report = json.load(f)
    if not report.get("methods"):
        return 0
    n = 0
    if part == "curves":
        n += plot_metric(report, run_dir, "faces", "faces in the global map", "mesh progression", "mesh_progression.png")
        n += plot_metric(report, run_dir, "map_bytes", "map memory (MB)", "map memory", "map_memory.png",
                         scale=1.0 / (1024 * 1024))
        n += plot_metric(report, run_dir, "frame_ms", "method time per frame (ms)", "frame time", "frame_time.png",
                         logy=True)
        n += plot_metric(report, run_dir, "stale_faces", "stale faces (> 2 cm from the scene at that frame)",
                         "stale faces", "stale_faces.png")
        n += plot_dynamics(report, run_dir)
        n += plot_metric(report, run_dir, "crack_pixels", "pixels seen through the map's cracks", "crack pixels",
                         "crack_pixels.png")
        n += plot_metric(report, run_dir, "layers", "surfaces within 5 cm behind the first hit (mean per ray)", "layers",
                         "layers.png")
        n += plot_metric(report, run_dir, "fscore", "F-score at the first tau", "quality over time", "quality.png")
        n += plot_accuracy(report, run_dir)
    if part == "pictures":
        n += plot_pictures(report, run_dir)
    return n


def plot_run_safely(task):
    """task: (run folder, part). (plots drawn, None) or (0, the error naming the run's report)."""
    run_dir, part = task
    try:
        return plot_run(run_dir, part), None
    except (OSError, ValueError, KeyError, TypeError) as e:
        return 0, "plot_report.py: %s: cannot plot (%s: %s)" % (os.path.join(run_dir, "report.json"), type(e).__name__, e)


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    root = sys.argv[1]
    runs = []
    if os.path.exists(os.path.join(root, "report.json")):
        runs.append(root)
    else:
        for name in sorted(os.listdir(root)):
            if os.path.exists(os.path.join(root, name, "report.json")):
                runs.append(os.path.join(root, name))
    if not runs:
        print("plot_report.py: no report.json under %s" % root, file=sys.stderr)
        return 1
    total = 0
    failed = 0
    # Each run's curves and its picture grids are two tasks, drawn in parallel, one process per
    # core: matplotlib is single-threaded, and a suite's plots took 7.8 s one after another on 2
    # cores. The grids take most of a run's time; halves balance better on the cores than runs.
    tasks = [(r, part) for r in runs for part in ("pictures", "curves")]
    workers = min(len(tasks), os.cpu_count() or 1)
    if workers > 1:
        with multiprocessing.get_context("fork").Pool(workers) as pool:
            results = pool.map(plot_run_safely, tasks, chunksize=1)
    else:
        results = [plot_run_safely(t) for t in tasks]
    errors = []
    for n, error in results:
        total += n
        if error and error not in errors:
            # A truncated or foreign report.json names itself (once); the other runs are still drawn.
            print(error, file=sys.stderr)
            errors.append(error)
            failed += 1
    print("drew %d plots in %d run folder(s)" % (total, len(runs)))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
