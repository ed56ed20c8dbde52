#!/usr/bin/env bash
# Plugins built the way a user builds one, out of the main CMake project:
#  - the example plugin (plugins/example) against the INSTALLED files (cmake --install to a
#    prefix, find_package(mabdi_bench) from there), run by the installed mabdi-bench next to the
#    built-ins; only its entry symbol is exported;
#  - the ABI header compiles as strict C99 and C++17;
#  - the project's own build made OctoMap's plugin (BUILD/plugins/libmabdi_octomap.so); its
#    sources also build out of the tree against the BUILD TREE (-Dmabdi_bench_DIR=BUILD) into a
#    folder of the test's own, and that one runs OctoMap on a box: the occupied leaves' bounds
#    match the box's within a voxel on every side.
# usage: plugin_build_test.sh BUILD_DIR SOURCE_DIR DATA_DIR
set -u
BUILD="$1"; SRC="$2"; DATA="$3"
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
fail() { echo "FAIL: $*"; exit 1; }
CC_=${CC:-cc}; CXX_=${CXX:-c++}

cmake --install "$BUILD" --prefix "$T/prefix" > "$T/install.log" 2>&1 || fail "install: $(tail -5 "$T/install.log")"
[ -f "$T/prefix/include/mabdi_bench/plugin.h" ] || fail "plugin.h not installed"
ls "$T"/prefix/lib*/cmake/mabdi_bench/mabdi_benchConfig.cmake > /dev/null 2>&1 || fail "no installed mabdi_benchConfig.cmake"
printf '#include <mabdi_bench/plugin.h>\nint main(void) { return (int)sizeof(mabdi_method) == 0; }\n' > "$T/h.c"
"$CC_" -std=c99 -Wall -Wextra -pedantic -Werror -I"$T/prefix/include" -c "$T/h.c" -o "$T/h.o" 2> "$T/c.log" || fail "plugin.h as C99: $(cat "$T/c.log")"
"$CXX_" -std=c++17 -Wall -Wextra -pedantic -Werror -x c++ -I"$T/prefix/include" -c "$T/h.c" -o "$T/h2.o" 2> "$T/c.log" ||
  fail "plugin.h as C++17: $(cat "$T/c.log")"

# The example, against the installed package only.
cmake -S "$SRC/plugins/example" -B "$T/example" -DCMAKE_PREFIX_PATH="$T/prefix" -DCMAKE_BUILD_TYPE=Release > "$T/cfg.log" 2>&1 ||
  fail "configure the example: $(tail -20 "$T/cfg.log")"
cmake --build "$T/example" > "$T/b.log" 2>&1 || fail "build the example: $(tail -20 "$T/b.log")"
SO="$T/example/libmabdi_example.so"
[ -f "$SO" ] || fail "no $SO"
exported=$(nm -D --defined-only "$SO" | awk '$2 == "T" {print $3}' | sort | tr '\n' ' ')
[ "$exported" = "mabdi_bench_plugin " ] || fail "the example exports more than its entry: $exported"
"$T/prefix/bin/mabdi-bench" run "$DATA/tiny_suite.json" --runs static --plugin "$SO" --methods append,last_frame \
  --out "$T/out" --no-plots --no-render > "$T/run.log" 2>&1 || fail "run the example: $(cat "$T/run.log")"
/usr/bin/python3 - "$T/out/summary.json" <<'PY' || fail "the example's figures: $(cat "$T/run.log")"
import json, sys
m = json.load(open(sys.argv[1]))["runs"][0]["methods"]
assert set(m) == {"append", "last_frame"}, sorted(m)
lf = m["last_frame"]
assert lf["status"] == "ok" and lf["faces"] > 0 and lf["quality"]["per_tau"][0]["fscore"] > 0, lf
PY

# OctoMap: the project's build made it; out of the tree, against the build tree, into $T/plugins
# (never over the build's own, which other tests load meanwhile); MABDI_PLUGIN_PATH finds that one.
[ -f "$BUILD/plugins/libmabdi_octomap.so" ] || fail "the build made no $BUILD/plugins/libmabdi_octomap.so"
cmake -S "$SRC/plugins/octomap" -B "$T/octomap-build" -Dmabdi_bench_DIR="$BUILD" -DMABDI_PLUGIN_OUTPUT_DIR="$T/plugins" \
  -DCMAKE_BUILD_TYPE=Release > "$T/ocfg.log" 2>&1 || fail "configure OctoMap's plugin: $(tail -20 "$T/ocfg.log")"
cmake --build "$T/octomap-build" > "$T/ob.log" 2>&1 || fail "build OctoMap's plugin: $(tail -20 "$T/ob.log")"
[ -f "$T/plugins/libmabdi_octomap.so" ] || fail "no $T/plugins/libmabdi_octomap.so"
export MABDI_PLUGIN_PATH="$T/plugins"
cat > "$T/box.json" <<'EOF2'
{"name": "box", "description": "A 0.6 x 0.8 x 0.6 m box in the air, off the voxel grid, seen from all around.",
 "objects": [{"name": "box", "box": {"size_m": [0.6, 0.8, 0.6], "center_m": [0.113, 0.912, -0.187]}}],
 "sensor": {"width_px": 96, "height_px": 72, "vfov_deg": 60, "min_depth_m": 0.3, "max_depth_m": 4.0},
 "trajectory": {"type": "helix", "pad_x_m": 2.5, "pad_z_m": 2.5, "y_m": [0.2, 1.6], "look_y_m": [0.9, 0.9], "turns": 1},
 "frames": 16}
EOF2
cat > "$T/octo.json" <<EOF2
{"name": "octo", "plugins": ["octomap"], "render": {"enabled": false}, "quality": {"max_samples": 2000, "max_reference": 2000},
 "methods": {"octomap": {"voxel_size_m": 0.05, "stride_px": 1}},
 "runs": [{"name": "box", "scene": "$T/box.json", "noise": "none"}]}
EOF2
"$BUILD/bin/mabdi-bench" run "$T/octo.json" --out "$T/octo" --no-plots > "$T/orun.log" 2>&1 || fail "OctoMap on the box: $(cat "$T/orun.log")"
/usr/bin/python3 - "$T/octo" <<'PY' || fail "OctoMap's box"
import json, struct, sys
d = sys.argv[1]
data = open(d + "/box/octomap.ply", "rb").read()
head, body = data.split(b"end_header\n", 1)
nv = int(head.split(b"element vertex ")[1].split()[0])
xyz = struct.unpack("<%df" % (3 * nv), body[:12 * nv])
lo = [min(xyz[i::3]) for i in range(3)]
hi = [max(xyz[i::3]) for i in range(3)]
blo, bhi, voxel = [-0.187, 0.512, -0.487], [0.413, 1.312, 0.113], 0.05
for a in range(3):
    assert abs(lo[a] - blo[a]) < voxel and abs(hi[a] - bhi[a]) < voxel, (a, lo, hi)
rep = json.load(open(d + "/box/report.json"))["methods"]["octomap"]
s = rep["summary"]
assert rep["status"] == "ok" and s["nodes"] > 0 and s["faces"] is None and s["map_bytes"] > 0, s
print("octomap box: occupied %s .. %s (box %s .. %s, voxel %.2f), %d nodes, %.1f kB" % (
    [round(v, 3) for v in lo], [round(v, 3) for v in hi], blo, bhi, voxel, s["nodes"], s["map_bytes"] / 1024))
PY
echo "PASS"
