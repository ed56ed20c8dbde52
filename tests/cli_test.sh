#!/usr/bin/env bash
# End-to-end through the command line: the tiny suite with plots, `plot`, `simulate`, and the
# promised non-zero exits with clear messages on bad input.
set -u
BIN="$1"; DATA="$2"
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
fail() { echo "FAIL: $*"; exit 1; }
# expect_exit CODE LOGFILE CMD...: runs CMD, output to LOGFILE, and checks its exit status.
expect_exit() {
  local want="$1" log="$2"; shift 2
  "$@" > "$log" 2>&1
  local got=$?
  [ "$got" = "$want" ] || fail "exit status $got, expected $want, from: $* -- $(cat "$log")"
}
# The plots need Debian's matplotlib; say so instead of failing on a missing picture below.
/usr/bin/python3 -c 'import matplotlib' 2> /dev/null ||
  fail "python3-matplotlib is not installed for /usr/bin/python3 (tools/bootstrap.sh installs it: apt-get install python3-matplotlib)"

"$BIN" run "$DATA/tiny_suite.json" --out "$OUT/tiny" --runs static > "$OUT/log" 2>&1 || fail "tiny suite exited non-zero: $(cat "$OUT/log")"
grep -q "median ms" "$OUT/log" || fail "no table on stdout"
grep -q "^\[run 1/1\] static mabdi: ok, [0-9]* faces, F-score 0\.[0-9]*, method [0-9.]* s, run [0-9.]* s$" "$OUT/log" || fail "no line per finished run and method on a pipe: $(cat "$OUT/log")"
for f in report.json mabdi.ply append.ply tsdf.ply mesh_progression.png map_memory.png frame_time.png meshes.png error.png progression.png; do
  [ -s "$OUT/tiny/static/$f" ] || fail "missing $f"
done
[ -s "$OUT/tiny/summary.json" ] || fail "missing summary.json"
# Large blocks on huge pages: the program re-executes itself with glibc's tunable, unless told not to.
huge() { /usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["context"]["malloc_huge_pages"])' "$1"; }
[ "$(huge "$OUT/tiny/static/report.json")" = on ] || fail "malloc_huge_pages is not on: $(huge "$OUT/tiny/static/report.json")"
MABDI_HUGE_PAGES=0 "$BIN" run "$DATA/tiny_suite.json" --out "$OUT/small" --runs static --methods append --frames 1 --no-quality --no-plots --no-render > "$OUT/log" 2>&1 ||
  fail "MABDI_HUGE_PAGES=0 run failed: $(cat "$OUT/log")"
[ "$(huge "$OUT/small/static/report.json")" = off ] || fail "MABDI_HUGE_PAGES=0 left malloc_huge_pages $(huge "$OUT/small/static/report.json")"
rm "$OUT/tiny/static/mesh_progression.png"
"$BIN" plot "$OUT/tiny" > /dev/null 2>&1 || fail "plot failed"
[ -s "$OUT/tiny/static/mesh_progression.png" ] || fail "plot did not redraw"

# render: the pictures again from the PLY files, from another camera, at another size.
rm "$OUT/tiny/static/meshes.png"
"$BIN" render "$OUT/tiny" --pose "0 0.0 1.2 3.0 0 0 0 1" --width 160 --height 120 > "$OUT/log" 2>&1 || fail "render failed: $(cat "$OUT/log")"
[ -s "$OUT/tiny/static/meshes.png" ] && [ -s "$OUT/tiny/static/renders/tsdf_pose_error.png" ] || fail "render did not redraw: $(ls "$OUT/tiny/static/renders")"
mkdir -p "$OUT/noply/run" && cp "$OUT/tiny/static/report.json" "$OUT/noply/run/"
expect_exit 2 "$OUT/err" "$BIN" render "$OUT/noply"
grep -q "no PLY mesh to render" "$OUT/err" || fail "render without PLY files: $(cat "$OUT/err")"
expect_exit 2 "$OUT/err" "$BIN" render "$OUT/tiny" --pose "1 2 3"
grep -q "a TUM line" "$OUT/err" || fail "render with a bad pose: $(cat "$OUT/err")"

"$BIN" simulate "$DATA/tiny_scene.json" --frames 3 --noise zbuffer --out "$OUT/sim" > /dev/null || fail "simulate failed"
[ "$(ls "$OUT/sim/depth" | wc -l)" = 3 ] || fail "simulate wrote $(ls "$OUT/sim/depth" | wc -l) frames"
for f in depth.txt groundtruth.txt camera.json preview.png; do [ -s "$OUT/sim/$f" ] || fail "simulate: missing $f"; done

# A simulated Kinect that looks real, with a pose error: both trajectories, the sensor in camera.json.
"$BIN" simulate "$DATA/tiny_scene.json" --frames 3 --noise structured_light --pose-error 3,0.2 --out "$OUT/sl" > /dev/null || fail "simulate structured_light failed"
for f in groundtruth.txt groundtruth_true.txt camera.json; do [ -s "$OUT/sl/$f" ] || fail "simulate --pose-error: missing $f"; done
grep -q '"sensor_model": "kinect_nguyen"' "$OUT/sl/camera.json" || fail "camera.json names no sensor model: $(cat "$OUT/sl/camera.json")"
cmp -s "$OUT/sl/groundtruth.txt" "$OUT/sl/groundtruth_true.txt" && fail "the handed-over poses are the true ones"
expect_exit 2 "$OUT/err" "$BIN" simulate "$DATA/tiny_scene.json" --pose-error 3 --out "$OUT/sl2"
grep -q "T_MM,ROT_DEG" "$OUT/err" || fail "bad --pose-error message: $(cat "$OUT/err")"
# The twin of a recorded clip: its TSDF mesh as a scene, the clip and its twins compared.
"$BIN" twin "$DATA/tum_fr1_xyz_3" --camera fr1 --out "$OUT/twin" --no-plots > "$OUT/log" 2>&1 || fail "twin failed: $(cat "$OUT/log")"
for f in twin.json index.html twin/tum_fr1_xyz_3_mesh.ply twin/tum_fr1_xyz_3_twin.json twin/suite.json \
         tum_fr1_xyz_3_twin_structured_light/report.json tum_fr1_xyz_3_twin_kinect/report.json; do
  [ -s "$OUT/twin/$f" ] || fail "twin: missing $f"
done
/usr/bin/python3 - "$OUT/twin/twin.json" <<'PY' || fail "twin.json lacks its figures"
import json, sys
t = json.load(open(sys.argv[1]))
names = [f["figure"] for f in t["figures"]]
for want in ["invalid_share_median", "abs_diff_median_m", "abs_diff_p90_m", "mabdi_novel_share_median",
             "mabdi_explained_1cm", "tsdf_explained_5cm", "rank_at_1cm"]:
    assert want in names, want
row = t["figures"][0]
assert isinstance(row["tum_fr1_xyz_3"], float) and "tum_fr1_xyz_3_twin_structured_light_ratio" in row, row
PY
grep -q "id='twin'" "$OUT/twin/index.html" || fail "index.html has no twin table"
# A cell id is a hash: one such as 28e243085831 reads as a float (infinity) and must still print as it is.
mkdir -p "$OUT/hash"
echo '{"suite": "h", "cells": {"total": 1, "by_status": {"ok": 1}}}' > "$OUT/hash/summary.json"
printf 'cell_id,run,label,status,faces,map_mb\n28e243085831,r,tsdf,ok,12,1.5\n' > "$OUT/hash/results.csv"
/usr/bin/python3 "$(dirname "$0")/../tools/report_html.py" "$OUT/hash" > "$OUT/log" 2>&1 || fail "report_html on a hash-like cell id: $(cat "$OUT/log")"
grep -q "<td>28e243085831</td>" "$OUT/hash/index.html" || fail "the cell id 28e243085831 is not printed as it is"
expect_exit 2 "$OUT/err" "$BIN" run --dataset "$DATA/tum_fr1_xyz_3" --camera fr1 --sensor-model laser --out "$OUT/sm"
grep -q "sensor_model" "$OUT/err" || fail "bad --sensor-model message: $(cat "$OUT/err")"

echo '{"name": "x", "objects": [], "bogus": 1}' > "$OUT/bad.json"
if "$BIN" simulate "$OUT/bad.json" --out "$OUT/bad" > "$OUT/err" 2>&1; then fail "bad scene accepted"; fi
grep -q "bad.json: field 'bogus'" "$OUT/err" || fail "bad scene message: $(cat "$OUT/err")"
if "$BIN" run no_such_suite --out "$OUT/x" > "$OUT/err" 2>&1; then fail "unknown suite accepted"; fi
grep -q "built-in suite" "$OUT/err" || fail "unknown suite message: $(cat "$OUT/err")"
[ ! -e "$OUT/x" ] || fail "an output folder was left for a suite that never ran"
if "$BIN" run "$DATA/tiny_suite.json" --set tsdf.voxel_size_m=-1 --out "$OUT/y" > "$OUT/err" 2>&1; then fail "bad --set accepted"; fi
grep -q "voxel_size_m" "$OUT/err" || fail "bad --set message: $(cat "$OUT/err")"
# Exit status 2: the command line or the input is wrong, nothing runs, nothing is written.
expect_exit 2 "$OUT/err" "$BIN" run "$DATA/tiny_suite.json" --runs nope --out "$OUT/r1"
grep -q "expected names of runs of suite 'tiny': static, noisy" "$OUT/err" || fail "unknown --runs message: $(cat "$OUT/err")"
expect_exit 2 "$OUT/err" "$BIN" run "$DATA/tiny_suite.json" --methods octomap --out "$OUT/r2"
grep -q "got octomap; expected methods of the suite: append, mabdi, mabdi_sampled, tsdf" "$OUT/err" || fail "unknown --methods message: $(cat "$OUT/err")"
expect_exit 2 "$OUT/err" "$BIN" run "$DATA/tiny_suite.json" --dataset "$DATA/tum_fr1_xyz_3" --out "$OUT/r3"
grep -q "a suite with dataset runs (this suite has only simulated ones)" "$OUT/err" || fail "--dataset message: $(cat "$OUT/err")"
expect_exit 2 "$OUT/err" "$BIN" plot "$OUT/no_such_folder"
grep -q "no_such_folder: results folder not found" "$OUT/err" || fail "plot on a missing folder: $(cat "$OUT/err")"
expect_exit 2 "$OUT/err" "$BIN" run "$DATA/tiny_suite.json" --threads 0 --out "$OUT/r6"
grep -q -- "--threads: Value 0 not in range 1 to 1024" "$OUT/err" || fail "--threads 0: $(cat "$OUT/err")"
expect_exit 2 "$OUT/err" "$BIN" run "$DATA/tiny_suite.json" --frames 0 --out "$OUT/r7"
grep -q -- "--frames: Value 0 not in range 1 to 1000000" "$OUT/err" || fail "--frames 0: $(cat "$OUT/err")"
expect_exit 2 "$OUT/err" "$BIN" fly
grep -q "unknown subcommand 'fly'; expected one of: run, simulate, twin, calibrate, plot, render" "$OUT/err" || fail "unknown subcommand: $(cat "$OUT/err")"

# --version: the version, the commit and the libraries'; --help prints help and runs nothing.
"$BIN" --version > "$OUT/ver" 2>&1 || fail "--version exited non-zero: $(cat "$OUT/ver")"
grep -q "^mabdi-bench [0-9.]* (commit [0-9a-z]*, " "$OUT/ver" && grep -q "Embree  *3\." "$OUT/ver" && grep -q "OpenVDB" "$OUT/ver" ||
  fail "--version lacks the version, commit or libraries: $(cat "$OUT/ver")"
BIN_ABS=$(readlink -f "$BIN")
(cd "$OUT" && "$BIN_ABS" --help > "$OUT/help" 2>&1) || fail "--help exited non-zero"
grep -q "Subcommands:" "$OUT/help" && ! grep -q "^results:" "$OUT/help" && [ ! -e "$OUT/results" ] || fail "--help ran something: $(tail -3 "$OUT/help")"

# calibrate: the sensor block as one JSON object (camera.json's keys, the offset, the report), and
# a camera file made of it is read back; the dataset is left as it was.
before=$(ls -la --time-style=+%s "$DATA/tum_fr1_xyz_3")
MABDI_CACHE_DIR="$OUT/cache" "$BIN" calibrate "$DATA/tum_fr1_xyz_3" --camera fr1 --json > "$OUT/calib.json" 2> "$OUT/err" || fail "calibrate --json: $(cat "$OUT/err")"
/usr/bin/python3 - "$OUT/calib.json" <<'PY' || fail "calibrate --json lacks its keys: $(cat "$OUT/calib.json")"
import json, sys
j = json.load(open(sys.argv[1]))
assert j["sensor_model"] == "coefficients"
for k in ("sensor_c0_m", "sensor_c2_per_m", "sensor_z0_m", "pose_error", "clock_offset_ms", "sigma_m_at_depth", "confidence", "quantisation"):
    assert k in j, k
assert set(j["sigma_m_at_depth"]) == {"1", "2", "3"} and j["sigma_m_at_depth"]["2"] > 0
assert len(j["pose_error"].split(",")) == 3
assert "depth_range_m" in j["confidence"] and "clock" in j["confidence"]
cam = {"width_px": 640, "height_px": 480, "fx": 517.3, "fy": 516.5, "cx": 318.6, "cy": 255.3, "depth_scale": 5000}
cam.update({k: v for k, v in j.items()})
json.dump(cam, open(sys.argv[1] + ".camera.json", "w"))
PY
[ -s "$OUT/cache/calibration/"*.json ] || fail "calibrate wrote no cache entry under MABDI_CACHE_DIR"
[ "$before" = "$(ls -la --time-style=+%s "$DATA/tum_fr1_xyz_3")" ] || fail "calibrate changed the dataset folder"
"$BIN" run --dataset "$DATA/tum_fr1_xyz_3" --camera "$OUT/calib.json.camera.json" --methods append --no-quality --no-plots --no-render \
  --out "$OUT/calib_run" > "$OUT/log" 2>&1 || fail "a camera file made of calibrate's output: $(cat "$OUT/log")"
expect_exit 2 "$OUT/err" "$BIN" calibrate "$OUT/nowhere"
grep -q "nowhere: dataset folder not found" "$OUT/err" || fail "calibrate of a missing folder: $(cat "$OUT/err")"
expect_exit 2 "$OUT/err" "$BIN" run tum_fr1_xyz --clock-offset-ms 2000
grep -q "clock-offset-ms" "$OUT/err" || fail "an impossible clock offset: $(cat "$OUT/err")"
expect_exit 2 "$OUT/err" "$BIN" run "$DATA/tiny_suite.json" --no-calibrate
grep -q "only simulated runs" "$OUT/err" || fail "--no-calibrate on a simulated suite: $(cat "$OUT/err")"
expect_exit 2 "$OUT/err" "$BIN" simulate table --frames 2 --pose-walk --out "$OUT/walk"
grep -q "pose-walk" "$OUT/err" || fail "--pose-walk without --pose-error: $(cat "$OUT/err")"
"$BIN" run --help | grep -q "INT in \[1 - 1024\]" || fail "run --help does not show the range of --threads"
for d in r1 r2 r3 r6 r7; do [ ! -e "$OUT/$d" ] || fail "an output folder $d was left by a refused command"; done
# Exit status 1: the suite ran, one of its runs failed; the other's results and summary.json exist.
sed -e 's#"scene": "tiny_scene.json", "frames": 4#"scene": "no_such_scene.json", "frames": 4#' \
    -e "s#\"tiny_scene.json\"#\"$DATA/tiny_scene.json\"#" "$DATA/tiny_suite.json" > "$OUT/broken_suite.json"
expect_exit 1 "$OUT/err" "$BIN" run "$OUT/broken_suite.json" --out "$OUT/r4" --no-plots --no-quality --methods mabdi
grep -q "no_such_scene.json" "$OUT/err" || fail "the failed run is not named: $(cat "$OUT/err")"
[ -s "$OUT/r4/summary.json" ] && [ -s "$OUT/r4/noisy/report.json" ] && [ -s "$OUT/r4/static/report.json" ] ||
  fail "a failed run lost the suite's results: $(ls -R "$OUT/r4")"

# Without matplotlib (a stand-in package that fails to import as a missing one does): a run still
# succeeds, with a warning that names the package; `plot` fails with exit status 1 and says so.
mkdir -p "$OUT/nompl/matplotlib"
echo 'raise ModuleNotFoundError("No module named '"'"'matplotlib'"'"'", name="matplotlib")' > "$OUT/nompl/matplotlib/__init__.py"
PYTHONPATH="$OUT/nompl" expect_exit 0 "$OUT/err" "$BIN" run "$DATA/tiny_suite.json" --runs static --methods append --no-quality --out "$OUT/r5"
grep -q "python3-matplotlib is missing" "$OUT/err" || fail "no word of the missing matplotlib: $(cat "$OUT/err")"
[ -s "$OUT/r5/static/report.json" ] || fail "a run without matplotlib lost its report"
PYTHONPATH="$OUT/nompl" expect_exit 1 "$OUT/err" "$BIN" plot "$OUT/r5"
grep -q "python3-matplotlib is missing" "$OUT/err" || fail "plot without matplotlib: $(cat "$OUT/err")"
# Cells: list them, run a grid from the command line (a list in --set, repetitions), rerun it (all
# skipped), merge it into another folder, compare it with itself; and the bad inputs of the verbs.
"$BIN" cells "$DATA/tiny_suite.json" --runs static --methods append,tsdf --set 'tsdf.voxel_size_m=[0.04,0.08]' --repetitions 2 > "$OUT/cells" ||
  fail "cells failed: $(cat "$OUT/cells")"
[ "$(wc -l < "$OUT/cells")" -eq 6 ] || fail "expected 6 cells (2 reps x 3 variants): $(cat "$OUT/cells")"
grep -q "static+rep=1  tsdf+voxel_size_m=0.08" "$OUT/cells" || fail "no variant name with its parameter: $(cat "$OUT/cells")"
GRID=(run "$DATA/tiny_suite.json" --runs static --methods append,tsdf --set 'tsdf.voxel_size_m=[0.04,0.08]' --repetitions 2 --no-render --out "$OUT/grid")
"$BIN" "${GRID[@]}" > "$OUT/log" 2>&1 || fail "grid run: $(cat "$OUT/log")"
grep -q "6 selected, 0 skipped" "$OUT/log" || fail "grid run: $(head -n 3 "$OUT/log")"
"$BIN" "${GRID[@]}" > "$OUT/log" 2>&1 || fail "grid rerun: $(cat "$OUT/log")"
grep -q "6 skipped" "$OUT/log" || fail "the rerun did not skip the finished cells: $(head -n 3 "$OUT/log")"
[ "$(wc -l < "$OUT/grid/results.csv")" -eq 7 ] || fail "results.csv: expected a header and 6 rows"
for f in index.html pareto.png summary.json; do [ -s "$OUT/grid/$f" ] || fail "grid: missing $f"; done
"$BIN" merge "$OUT/grid" --out "$OUT/merged" --no-plots > "$OUT/log" 2>&1 || fail "merge --out: $(cat "$OUT/log")"
[ -s "$OUT/merged/static+rep=0/report.json" ] || fail "merge --out wrote no report"
"$BIN" compare "$OUT/grid" "$OUT/grid" > "$OUT/log" 2>&1 || fail "compare with itself: $(cat "$OUT/log")"
grep -q "3 cells matched, 0 unmatched; 0 counts differ" "$OUT/log" || fail "compare: $(tail -n 1 "$OUT/log")"
# Four shards at once into one folder (as Slurm tasks start): none clashes, and their merge equals
# the whole run's counts.
pids=()
for i in 0 1 2 3; do "$BIN" run "$DATA/tiny_suite.json" --shard $i/4 --no-plots --no-render --out "$OUT/shards" > "$OUT/shard$i.log" 2>&1 & pids+=($!); done
for p in "${pids[@]}"; do wait "$p" || fail "a shard failed: $(cat "$OUT"/shard*.log)"; done
[ "$(ls "$OUT/shards/cells" | wc -l)" -eq 8 ] || fail "4 shards wrote $(ls "$OUT/shards/cells" | wc -l) cells, expected 8"
"$BIN" merge "$OUT/shards" --no-plots > /dev/null 2>&1 || fail "merge of the shards failed"
"$BIN" run "$DATA/tiny_suite.json" --no-plots --no-render --out "$OUT/whole" > /dev/null 2>&1 || fail "the whole run failed"
"$BIN" compare "$OUT/whole" "$OUT/shards" > "$OUT/log" 2>&1 || fail "the shards' counts differ from the whole run's: $(grep DIFFERS "$OUT/log")"
expect_exit 2 "$OUT/err" "$BIN" run "$DATA/tiny_suite.json" --shard 3/2 --out "$OUT/bad"
grep -q "field '--shard': got \"3/2\"; expected I/N with 0 <= I < N" "$OUT/err" || fail "bad --shard: $(cat "$OUT/err")"
expect_exit 2 "$OUT/err" "$BIN" run "$DATA/tiny_suite.json" --cell 0123456789ab --out "$OUT/bad"
grep -q "the id of a cell of this suite" "$OUT/err" || fail "unknown --cell: $(cat "$OUT/err")"
expect_exit 2 "$OUT/err" "$BIN" merge "$OUT/nowhere"
grep -q "nowhere: results folder not found" "$OUT/err" || fail "merge of a missing folder: $(cat "$OUT/err")"
expect_exit 2 "$OUT/err" "$BIN" compare "$OUT/grid" "$OUT/nowhere"
grep -q "nowhere: results folder not found" "$OUT/err" || fail "compare with a missing folder: $(cat "$OUT/err")"
echo '{"schema": "mabdi-bench.cell/1", "id": 3' > "$OUT/grid/cells/zzzz.json"
"$BIN" merge "$OUT/grid" --no-plots > "$OUT/log" 2>&1 || fail "merge with a corrupt cell file: $(cat "$OUT/log")"
grep -q "warning: skipped.*zzzz.json" "$OUT/log" || fail "a corrupt cell file is not named: $(cat "$OUT/log")"
expect_exit 2 "$OUT/err" "$BIN" slurm "$DATA/tiny_suite.json" --out "$OUT/sl" --time "1 hour"
grep -q "expected a Slurm time limit" "$OUT/err" || fail "bad --time: $(cat "$OUT/err")"
echo "cli_test: all checks passed"
