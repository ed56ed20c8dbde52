#!/usr/bin/env python3
"""The median per-frame time of some stages of two methods, and their ratio, in every run of a
results folder (from the runs' report.json), with faces, map MB and F-score at the first tau.

usage: /usr/bin/python3 tools/stage_ratio.py DIR METHOD_A METHOD_B [STAGES]
  STAGES: comma-separated stage names summed per frame (default: allocate,integrate)
e.g. tools/stage_ratio.py results/peers tsdf open3d_tsdf   (the built-in TSDF against Open3D's)
"""
import json
import os
import statistics
import sys


def main(argv):
    if len(argv) < 4:
        sys.exit(__doc__)
    folder, a, b = argv[1], argv[2], argv[3]
    stages = (argv[4] if len(argv) > 4 else "allocate,integrate").split(",")
    print("%-16s %-14s %12s %10s %9s %8s" % ("run", "method", "stages ms", "faces", "map MB", "F-score"))
    for run in sorted(os.listdir(folder)):
        path = os.path.join(folder, run, "report.json")
        if not os.path.isfile(path):
            continue
        with open(path) as f:
            report = json.load(f)
        medians = {}
        for label in (a, b):
            m = report["methods"].get(label)
            if m is None or m.get("status") != "ok":
                print("%-16s %-14s %s" % (run, label, "missing or not ok"))
                continue
            per_frame = [sum(fr["stages_ms"].get(s, 0.0) for s in stages) for fr in m["frames"]]
            medians[label] = statistics.median(per_frame)
            summ = m.get("summary") or {}
            q = summ.get("quality") or {}
            per_tau = q.get("per_tau") or []
            f1 = per_tau[0].get("fscore") if per_tau else None
            tau = "%g cm" % (100 * per_tau[0]["tau_m"]) if per_tau else ""
            print("%-16s %-14s %12.2f %10s %9.1f %8s %s" % (run, label, medians[label], summ.get("faces"),
                                                         summ.get("map_bytes", 0) / 2**20,
                                                         "-" if f1 is None else "%.3f" % f1, tau))
        if len(medians) == 2:
            print("%-16s %-14s %12.2fx" % (run, b + "/" + a, medians[b] / medians[a]))


if __name__ == "__main__":
    main(sys.argv)
