#!/usr/bin/env python3
"""Calibration against the simulator, where the truth is known (calib/calibration.hpp).

For each noise model (kinect, structured_light, zbuffer) and each pose error (white, walk), with a
known clock offset, `mabdi-bench simulate` writes the scene table_wobble as a recording, and
`mabdi-bench calibrate --json` measures it. Prints one markdown table per noise model: sigma(z) at
1, 2 and 3 m, the pose sigma (per frame for white, per step for a walk) and the clock offset,
each against the truth, with the error in percent (ms for the clock).

    tools/calibration_check.py build/bin/mabdi-bench [--out DIR] [--seed S] [--clock-offset-ms C]
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile

NGUYEN = (0.0012, 0.0019, 0.4)


def truth_sigma(model, z):
    if model == "kinect":
        return 1.425e-3 * z * z
    if model == "zbuffer":  # s z^2 (f - n) / (f n) with s = 0.002, n = 0.8, f = 4 (the table's range)
        return 0.002 * z * z * (4.0 - 0.8) / (4.0 * 0.8)
    c0, c2, z0 = NGUYEN  # structured_light: Nguyen's axial sigma (10-60 degrees)
    return c0 + c2 * (z - z0) ** 2


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("binary")
    ap.add_argument("--out", default=None)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--clock-offset-ms", type=float, default=33.0)
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix="calibration_check_")
    # White error per frame; a walk's steps; and none, where what calibration reports is its floor.
    poses = [("white", "2,0.1", False, 2.0, 0.1), ("walk", "1,0.05", True, 1.0, 0.05), ("none", "", False, 0.0, 0.0)]
    worst = 0.0
    for model in ("kinect", "structured_light", "zbuffer"):
        print(f"\n### {model} (clock offset {a.clock_offset_ms:+g} ms, seed {a.seed})\n")
        print("| pose error | sigma 1 m mm (truth) | 2 m | 3 m | pose t mm (truth) | rot deg (truth) | model | clock ms (truth) | calibrate s |")
        print("|---|---:|---:|---:|---:|---:|---|---:|---:|")
        for name, spec, walk, t_true, r_true in poses:
            d = os.path.join(out, f"{model}_{name}")
            cmd = [a.binary, "simulate", "table_wobble", "--noise", model, "--seed", str(a.seed),
                   "--clock-offset-ms", str(a.clock_offset_ms), "--out", d] + (["--pose-error", spec] if spec else [])
            if walk:
                cmd.append("--pose-walk")
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            j = json.loads(subprocess.run([a.binary, "calibrate", d, "--json", "--no-cache"], check=True,
                                          capture_output=True, text=True).stdout)
            cells = []
            for z in (1, 2, 3):
                est, tru = j["sigma_m_at_depth"][str(z)] * 1000, truth_sigma(model, z) * 1000
                err = 100 * (est / tru - 1)
                worst = max(worst, abs(err) / 15)
                cells.append(f"{est:.2f} ({tru:.2f}, {err:+.0f}%)")
            p = j["confidence"]["pose"]
            t_est = p["walk_step_t_mm"] if walk else p["t_mm"]
            r_est = p["walk_step_rot_deg"] if walk else p["rot_deg"]
            if t_true > 0:
                et, er = 100 * (t_est / t_true - 1), 100 * (r_est / r_true - 1)
                worst = max(worst, abs(et) / 25, abs(er) / 25)
                t_s, r_s = f"{t_est:.2f} ({t_true}, {et:+.0f}%)", f"{r_est:.3f} ({r_true}, {er:+.0f}%)"
            else:
                t_s, r_s = f"{t_est:.2f} (0: the floor)", f"{r_est:.3f} (0: the floor)"
            clock = j["clock_offset_ms"]
            ec = (clock - a.clock_offset_ms) if clock is not None else float("inf")
            worst = max(worst, abs(ec) / 5)
            clock_s = f"{clock:+.1f} ({a.clock_offset_ms:+g})" if clock is not None else "no clear peak"
            print(f"| {name} {spec}{' (walk steps)' if walk else ''} | {cells[0]} | {cells[1]} | {cells[2]} | "
                  f"{t_s} | {r_s} | {p['model']} | {clock_s} | "
                  f"{j['calibration']['seconds']:.2f} |")
    print(f"\nworst error over its target (sigma 15%, pose 25%, clock 5 ms): {worst:.2f}")
    return 0 if worst <= 1.0 else 1


if __name__ == "__main__":
    sys.exit(main())
