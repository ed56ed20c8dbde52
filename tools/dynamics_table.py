#!/usr/bin/env python3
"""Print, per run of a finished suite, a markdown table of the map against the changing world.

usage: dynamics_table.py DIR   -- DIR holds summary.json (mabdi-bench run --out DIR)

Columns: final faces, map MB, frame median ms, stale faces and missing surface (median over the
frames of motion from the third on, and at the end), the two moving-object ratios
(stale / moving-object faces, moving missing / moving seen area), and F-score at the first tau
(depth-consistency "explained" share for recorded runs). See results/README.md.
"""
import json
import os
import sys


def fmt(v, spec):
    return "-" if v is None else format(v, spec)


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    path = os.path.join(sys.argv[1], "summary.json")
    try:
        with open(path) as f:
            summary = json.load(f)
    except (OSError, ValueError) as e:
        print("dynamics_table.py: cannot read %s: %s" % (path, e), file=sys.stderr)
        return 1
    for run in summary.get("runs", []):
        print("\n### %s (%s)\n" % (run["name"], run.get("status", "?")))
        print("| method | faces | map MB | frame ms | stale (motion / end) | missing m2 (motion / end) "
              "| stale per moving face | moving missing share | F@tau0 |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for label, m in run.get("methods", {}).items():
            d = m.get("dynamics") or {}
            q = m.get("quality") or {}
            f1 = None
            if q.get("per_tau"):
                t0 = q["per_tau"][0]
                f1 = t0.get("fscore", t0.get("explained_ratio"))
            mb = m["map_bytes"] / (1024.0 * 1024.0) if m.get("map_bytes") is not None else None
            print("| %s | %s | %s | %s | %s / %s | %s / %s | %s | %s | %s |" % (
                label if m.get("status") == "ok" else "%s (%s)" % (label, m.get("status")),
                fmt(m.get("faces"), ",.0f"), fmt(mb, ".1f"), fmt(m.get("frame_ms_median"), ".1f"),
                fmt(d.get("stale_faces_motion_median"), ",.0f"), fmt(d.get("stale_faces_end"), ",.0f"),
                fmt(d.get("missing_area_m2_motion_median"), ".4f"), fmt(d.get("missing_area_m2_end"), ".4f"),
                fmt(d.get("stale_per_moving_face_motion_median"), ".3f"),
                fmt(d.get("moving_missing_share_motion_median"), ".3f"), fmt(f1, ".3f")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
