#!/usr/bin/env python3
"""The long-run memory slope of every method (suite long_run).

usage: memory_slope.py DIR   -- DIR holds one run folder per method (report.json each)
For each method: the per-frame process RSS minus the method's map and index bytes (the index: what
it keeps beside the map to update or show it, such as Embree's copy of a mesh and its BVHs), fitted by least squares
over the frames after the first 100 (warm-up: first allocations, the first BVHs), as MB per 1,000
frames, and the fitted value at the last frame against the fitted value at frame 100: 'flat' when
it has grown by at most 5%. The same fit over the second half of the run (the map of long_run has
covered the table by then and grows slowly) is shown beside it, as information.
"""
import json
import os
import sys


def fit(xs, ys):
    n = len(xs)
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    b = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx else 0.0
    return my - b * mx, b


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    root = sys.argv[1]
    print("| run | method | frames | map + index at end (MB) | RSS - map - index at 100 (MB) | at end (MB) | slope (MB / 1,000 frames) | growth | flat | second half: slope | growth |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---|---:|---:|")
    worst = 0.0
    for name in sorted(os.listdir(root)):
        path = os.path.join(root, name, "report.json")
        if not os.path.exists(path):
            continue
        rep = json.load(open(path))
        for label, m in rep["methods"].items():
            fr = [f for f in m["frames"] if f["frame"] >= 100]
            if len(fr) < 10:
                continue
            xs = [f["frame"] for f in fr]
            ys = [(f["rss_bytes"] - f["map_bytes"] - f.get("index_bytes", 0)) / 2**20 for f in fr]
            a, b = fit(xs, ys)
            start, end = a + b * xs[0], a + b * xs[-1]
            growth = (end - start) / start if start else 0.0
            worst = max(worst, growth)
            half = [f for f in fr if f["frame"] >= len(m["frames"]) // 2]
            hx = [f["frame"] for f in half]
            hy = [(f["rss_bytes"] - f["map_bytes"] - f.get("index_bytes", 0)) / 2**20 for f in half]
            ha, hb = fit(hx, hy)
            hs, he = ha + hb * hx[0], ha + hb * hx[-1]
            last = m["frames"][-1]
            held = (last["map_bytes"] + last.get("index_bytes", 0)) / 2**20
            print("| %s | %s | %d | %.1f | %.1f | %.1f | %+.2f | %+.1f%% | %s | %+.2f | %+.1f%% |" % (
                name, label, len(m["frames"]), held, start, end, 1000 * b, 100 * growth, "yes" if growth <= 0.05 else "no",
                1000 * hb, 100 * (he - hs) / hs if hs else 0.0))
    return 0 if worst <= 0.05 else 1


if __name__ == "__main__":
    sys.exit(main())
