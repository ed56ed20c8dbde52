#!/usr/bin/env bash
# End-to-end through the command line: the tiny suite with plots, `plot`, `simulate`, and the
# promised non-zero exits with clear messages on bad input.
set -u
BIN="$1"; DATA="$2"
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

"$BIN" run "$DATA/tiny_suite.json" --out "$OUT/tiny" --runs static > "$OUT/log" 2>&1 || fail "tiny suite exited non-zero: $(cat "$OUT/log")"
grep -q "median ms" "$OUT/log" || fail "no table on stdout"
for f in report.json mabdi.ply append.ply tsdf.ply mesh_progression.png map_memory.png frame_time.png; do
  [ -s "$OUT/tiny/static/$f" ] || fail "missing $f"
done
[ -s "$OUT/tiny/summary.json" ] || fail "missing summary.json"
rm "$OUT/tiny/static/mesh_progression.png"
"$BIN" plot "$OUT/tiny" > /dev/null 2>&1 || fail "plot failed"
[ -s "$OUT/tiny/static/mesh_progression.png" ] || fail "plot did not redraw"

"$BIN" simulate "$DATA/tiny_scene.json" --frames 3 --noise zbuffer --out "$OUT/sim" > /dev/null || fail "simulate failed"
[ "$(ls "$OUT/sim/depth" | wc -l)" = 3 ] || fail "simulate wrote $(ls "$OUT/sim/depth" | wc -l) frames"
for f in depth.txt groundtruth.txt camera.json preview.png; do [ -s "$OUT/sim/$f" ] || fail "simulate: missing $f"; done

echo '{"name": "x", "objects": [], "bogus": 1}' > "$OUT/bad.json"
if "$BIN" simulate "$OUT/bad.json" --out "$OUT/bad" > "$OUT/err" 2>&1; then fail "bad scene accepted"; fi
grep -q "bad.json: field 'bogus'" "$OUT/err" || fail "bad scene message: $(cat "$OUT/err")"
if "$BIN" run no_such_suite --out "$OUT/x" > "$OUT/err" 2>&1; then fail "unknown suite accepted"; fi
grep -q "built-in suite" "$OUT/err" || fail "unknown suite message: $(cat "$OUT/err")"
[ ! -e "$OUT/x" ] || fail "an output folder was left for a suite that never ran"
if "$BIN" run "$DATA/tiny_suite.json" --set tsdf.voxel_size_m=-1 --out "$OUT/y" > "$OUT/err" 2>&1; then fail "bad --set accepted"; fi
grep -q "voxel_size_m" "$OUT/err" || fail "bad --set message: $(cat "$OUT/err")"
echo "cli_test: all checks passed"
