#!/usr/bin/env bash
# Tries bad inputs through the command line and prints a markdown table: what was tried, the exit
# status, and the first line the tool printed (issue 18). usage: tools/bad_inputs.sh BIN
set -u
BIN="${1:-build/bin/mabdi-bench}"
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
DATA="$ROOT/tests/data"
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
n=0
row() {  # row "what" cmd...
  local what="$1"; shift
  "$@" > "$W/out" 2>&1
  local rc=$?
  local msg
  # The tool's own message first (an error, a failed run, a warning), else the first line.
  msg=$(grep -m1 -E "^(error|warning|run .* failed|run .*: frame)" "$W/out" || grep -m1 -E "failed|error" "$W/out" || head -1 "$W/out")
  if grep -q "^plotting failed" "$W/out"; then msg="$msg / $(grep -m1 "report.json" "$W/out")"; fi
  msg=${msg//$W/W}; msg=${msg//$ROOT/.}; msg=${msg//|/\\|}
  n=$((n + 1))
  printf '| %d | %s | %d | %s |\n' "$n" "$what" "$rc" "${msg:0:220}"
}
suite() { echo "$1" > "$W/s$n.json"; row "suite: $2" "$BIN" run "$W/s$n.json" --out "$W/o$n" --no-plots --no-render --no-quality; }
scene() { echo "$1" > "$W/scene$n.json"; row "scene: $2" "$BIN" simulate "$W/scene$n.json" --frames 2 --out "$W/o$n"; }
echo "| # | bad input | exit | what mabdi-bench says |"
echo "|---:|---|---:|---|"
R='"runs": [{"name": "a", "scene": "table", "frames": 2}]'
suite '{"methods": {"mabdi": {}}, '"$R"', "extra": 1}' "an unknown top-level key"
suite '{"methods": {"mabdi": {}}, "runs": []}' "no runs"
suite '{"methods": {"voxblox": {}}, '"$R"'}' "an unknown method"
suite '{"methods": {"mabdi": {"treshold": 1}}, '"$R"'}' "a misspelt parameter"
suite '{"methods": {"tsdf": {"voxel_size_m": -1}}, '"$R"'}' "a negative voxel size"
suite '{"methods": {"tsdf": {"weighting": 3}}, '"$R"'}' "a parameter of the wrong type"
suite '{"methods": {"tsdf": {"mesh_update": "sometimes"}}, '"$R"'}' "an unknown TSDF mesh update"
suite '{"methods": {"mabdi": {"map.max_patches": -1}}, '"$R"'}' "a negative patch bound"
suite '{"methods": {"mabdi": {}}, "quality": {"max_reference": 10}, '"$R"'}' "too few reference points for completeness"
suite '{"methods": {"mabdi": {"units": "fast"}}, '"$R"'}' "unknown MABDI units"
suite '{"methods": {"mabdi": {"removal.method": "sometimes"}}, '"$R"'}' "an unknown MABDI removal"
suite '{"methods": {"mabdi": {"mode": "adaptive"}}, '"$R"'}' "an old MABDI parameter name (mode)"
suite '{"methods": {"mabdi": {}}, "runs": [{"name": "../x", "scene": "table"}]}' "a run name that climbs out of --out"
suite '{"methods": {"../../etc": {"method": "mabdi"}}, '"$R"'}' "a method label that climbs out"
suite '{"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": "table", "frames": 0}]}' "zero frames"
suite '{"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": "table", "noise": "loud"}]}' "an unknown noise model"
suite '{"methods": {"mabdi": {}}, "runs": [{"name": "a"}]}' "a run with neither scene nor dataset"
suite '{"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": "table"}, {"name": "a", "scene": "table"}]}' "two runs of one name"
suite '{"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": "table", "only": ["tdsf"]}]}' "only: an unknown label"
suite '{"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": "table", "render": {"width_px": 3}}]}' "a picture 3 pixels wide"
suite '{"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": "table", "quality": {"taus_m": [-1]}}]}' "a negative quality tau"
suite '{"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": "table", "frames": 2' "a truncated suite file"
suite '[1, 2]' "a suite that is not an object"
suite '{"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": "no_such_scene", "frames": 2}]}' "a missing scene (the run fails, the suite goes on)"
O='"objects": [{"name": "b", "box": {"size_m": [1, 1, 1], "center_m": [0, 0.5, 0]}}]'
scene '{"name": "x", '"$O"', "bogus": 1}' "an unknown key"
scene '{"name": "x", "objects": [{"name": "b", "box": {"size_m": [-1, 1, 1], "center_m": [0, 0, 0]}}]}' "a negative box size"
scene '{"name": "x", "objects": [{"name": "b", "box": {"size_m": "big"}}]}' "a size of the wrong type"
scene '{"name": "x", "objects": [{"name": "c", "cylinder": {"radius_m": 0.1, "height_m": 1, "facets": 2}}]}' "a cylinder of 2 facets"
scene '{"name": "x", "objects": [{"name": "m", "mesh": {"file": "no_such_mesh.ply"}}]}' "a missing mesh file"
printf 'ply\nformat ascii 1.0\nelement vertex 3\nthis is not a ply\n' > "$W/bad.ply"
scene '{"name": "x", "objects": [{"name": "m", "mesh": {"file": "'"$W"'/bad.ply"}}]}' "a corrupt mesh file"
scene '{"name": "x", "objects": [{"name": "m", "mesh": {"file": "/dev/zero"}}]}' "a mesh that is a device"
scene '{"name": "x", '"$O"', "events": [{"object": "ghost", "action": "appear", "frame": 1}]}' "an event on an unknown object"
scene '{"name": "x", '"$O"', "sensor": {"width_px": 0}}' "a sensor 0 pixels wide"
scene '{"name": "x", '"$O"', "sensor": {"min_depth_m": 3, "max_depth_m": 1}}' "a near limit beyond the far one"
scene '{"name": "x", '"$O"', "trajectory": {"type": "spiral"}}' "an unknown trajectory"
scene '{"name": "x", '"$O"', "motions": [{"object": "b", "keyframes": [{"frame": 5, "position_m": [0, 0, 0]}, {"frame": 2, "position_m": [1, 0, 0]}]}]}' "motion keyframes out of order"
scene '{"name": "x", '"$O"', "motions": [{"object": "b", "keyframes": [{"frame": 0, "position_m": [0, 0, 0], "quat_xyzw": [0, 0, 0, 2]}, {"frame": 3, "position_m": [1, 0, 0]}]}]}' "a quaternion that is not unit"
row "scene: a built-in name that does not exist" "$BIN" simulate no_such_builtin --out "$W/o"
# Datasets: copies of the shipped three frames, broken one way each.
ds() { rm -rf "$W/ds"; cp -r "$DATA/tum_fr1_xyz_3" "$W/ds"; }
ds; rm "$W/ds/depth.txt"; rm -rf "$W/ds/depth"
row "dataset: no depth.txt and no depth/ folder" "$BIN" run --dataset "$W/ds" --camera fr1 --out "$W/o" --no-plots --no-render
ds; echo "1305031102.160407 depth/missing.png" >> "$W/ds/depth.txt"
row "dataset: a listed PNG that is missing" "$BIN" run --dataset "$W/ds" --camera fr1 --out "$W/o" --no-plots --no-render --methods append --no-quality
ds; f=$(ls "$W/ds/depth" | sed -n 3p); head -c 500 "$W/ds/depth/$f" > "$W/ds/t"; mv "$W/ds/t" "$W/ds/depth/$f"
row "dataset: frame 2's PNG cut to 500 bytes (mid-run)" "$BIN" run --dataset "$W/ds" --camera fr1 --out "$W/o2" --no-plots --no-render --methods append --no-quality
ds; /usr/bin/python3 -c "
import struct,zlib,sys
def chunk(t,d): return struct.pack('>I',len(d))+t+d+struct.pack('>I',zlib.crc32(t+d)&0xffffffff)
raw=b''.join(b'\0'+bytes(640) for _ in range(480))
open(sys.argv[1],'wb').write(b'\x89PNG\r\n\x1a\n'+chunk(b'IHDR',struct.pack('>IIBBBBB',640,480,8,0,0,0,0))+chunk(b'IDAT',zlib.compress(raw))+chunk(b'IEND',b''))
" "$W/ds/depth/$(ls "$W/ds/depth" | sed -n 1p)"
row "dataset: an 8-bit PNG" "$BIN" run --dataset "$W/ds" --camera fr1 --out "$W/o3" --no-plots --no-render --methods append --no-quality
ds; printf '1305031102.16 1 2 3 nan 0 0 1\n' > "$W/ds/groundtruth.txt"
row "dataset: a groundtruth.txt with only a NaN pose" "$BIN" run --dataset "$W/ds" --camera fr1 --out "$W/o4" --no-plots --no-render
ds; echo '{"width_px": -640, "height_px": 480, "fx": 517.3, "fy": 516.5, "cx": 318.6, "cy": 255.3}' > "$W/ds/camera.json"
row "dataset: a camera.json with a negative width" "$BIN" run --dataset "$W/ds" --out "$W/o5" --no-plots --no-render
ds
row "dataset: a camera name that does not exist" "$BIN" run --dataset "$W/ds" --camera fr9 --out "$W/o6" --no-plots --no-render
# Flags.
row "flag: --threads 0" "$BIN" run "$DATA/tiny_suite.json" --threads 0 --out "$W/f"
row "flag: --frames -3" "$BIN" run "$DATA/tiny_suite.json" --frames -3 --out "$W/f"
row "flag: --seed -1" "$BIN" run "$DATA/tiny_suite.json" --seed -1 --out "$W/f"
row "flag: --max-map-mb 0" "$BIN" run "$DATA/tiny_suite.json" --max-map-mb 0 --out "$W/f"
row "flag: --quality-every -1" "$BIN" run "$DATA/tiny_suite.json" --quality-every -1 --out "$W/f"
row "flag: --frames ten" "$BIN" run "$DATA/tiny_suite.json" --frames ten --out "$W/f"
row "flag: an unknown flag" "$BIN" run "$DATA/tiny_suite.json" --fast
row "flag: --set on an unknown parameter" "$BIN" run "$DATA/tiny_suite.json" --set tsdf.voxel=1 --out "$W/f"
row "flag: --runs naming no run" "$BIN" run "$DATA/tiny_suite.json" --runs nope --out "$W/f"
row "flag: --methods naming no method" "$BIN" run "$DATA/tiny_suite.json" --methods octomap --out "$W/f"
row "flag: --dataset with a suite of simulated runs" "$BIN" run "$DATA/tiny_suite.json" --dataset "$DATA/tum_fr1_xyz_3" --out "$W/f"
row "flag: --format kitti" "$BIN" run --dataset "$DATA/tum_fr1_xyz_3" --format kitti --out "$W/f"
row "subcommand: fly" "$BIN" fly
row "subcommand: none" "$BIN"
row "plot: a missing folder" "$BIN" plot "$W/nothing"
mkdir -p "$W/trunc/r"; echo '{"schema": "mabdi-bench.report/1", "run": {' > "$W/trunc/r/report.json"
row "plot: a truncated report.json" "$BIN" plot "$W/trunc"
row "render: a truncated report.json" "$BIN" render "$W/trunc"
"$BIN" run "$DATA/tiny_suite.json" --runs static --methods append --no-plots --no-quality --out "$W/noply" > /dev/null 2>&1
rm -f "$W"/noply/static/*.ply
row "render: a folder without PLY files" "$BIN" render "$W/noply"
row "render: a pose of 3 numbers" "$BIN" render "$W/trunc" --pose "1 2 3"
row "render: --width 8" "$BIN" render "$W/trunc" --width 8
row "simulate: --noise loud" "$BIN" simulate "$DATA/tiny_scene.json" --noise loud --out "$W/sim"
suite '{"methods": {"tsdf": {"voxel_size_m": []}}, '"$R"'}' "an empty grid list"
suite '{"repetitions": 0, "methods": {"mabdi": {}}, '"$R"'}' "zero repetitions"
suite '{"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": ["table", "a b"], "frames": 2}]}' "a grid scene that does not exist (that run fails, exit 1)"
row "flag: --shard 3/2" "$BIN" run "$DATA/tiny_suite.json" --shard 3/2 --out "$W/f"
row "flag: --cell naming no cell" "$BIN" run "$DATA/tiny_suite.json" --cell 0123456789ab --out "$W/f"
row "flag: --repetitions 0" "$BIN" run "$DATA/tiny_suite.json" --repetitions 0 --out "$W/f"
row "merge: a missing folder" "$BIN" merge "$W/nothing"
mkdir -p "$W/nocells"
row "merge: a folder without cells" "$BIN" merge "$W/nocells"
"$BIN" run "$DATA/tiny_suite.json" --runs static --methods append --no-plots --no-quality --no-render --out "$W/cells" > /dev/null 2>&1
row "compare: a missing folder" "$BIN" compare "$W/cells" "$W/nothing"
row "compare: a folder without results" "$BIN" compare "$W/cells" "$W/nocells"
echo '{"schema": "mabdi-bench.cell/1", "id": ' > "$W/cells/cells/truncated.json"
row "merge: a truncated cell file (the others merge)" "$BIN" merge "$W/cells" --no-plots
echo '{"schema": "mabdi-bench.cells/0"}' > "$W/cells/cells.json"
row "merge: a manifest of another schema" "$BIN" merge "$W/cells" --no-plots
row "slurm: --time of words" "$BIN" slurm "$DATA/tiny_suite.json" --out "$W/sl" --time "1 hour"
row "slurm: --max-parallel 0" "$BIN" slurm "$DATA/tiny_suite.json" --out "$W/sl" --max-parallel 0
# Real sensors and the simulated Kinect (issues 30, 31).
suite '{"methods": {"mabdi": {"sensor.model": "lidar"}}, '"$R"'}' "an unknown MABDI sensor model"
suite '{"methods": {"mabdi": {"sensor.model": "auto", "classify.free_space_sigmas": 1, "classify.threshold_sigmas": 3}}, '"$R"'}' "a free-space threshold inside the supporting band"
suite '{"methods": {"mabdi": {"removal.method": "evidence", "evidence.conflict_frames": 1}}, '"$R"'}' "removal after one frame"
suite '{"methods": {"mabdi": {"adapt.method": "gauss"}}, '"$R"'}' "an unknown vertex update"
suite '{"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": "table", "noise": "structured_light", "structured_light": {"baseline_m": 0.1}}]}' "an unknown structured-light parameter"
suite '{"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": "table", "pose_error": {"model": "white", "t_mm": -3}}]}' "a negative pose error"
suite '{"methods": {"mabdi": {}}, "runs": [{"name": "a", "dataset": "x", "pose_error": {"model": "walk"}}]}' "a pose error model for a recording"
suite '{"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": "table", "layers": {"window_m": 0}}]}' "a zero layers window"
row "flag: --sensor-model laser" "$BIN" run --dataset "$DATA/tum_fr1_xyz_3" --camera fr1 --sensor-model laser --out "$W/f"
row "flag: --pose-error on a suite of simulated runs" "$BIN" run "$DATA/tiny_suite.json" --pose-error mocap --out "$W/f"
row "simulate: --pose-error 3" "$BIN" simulate "$DATA/tiny_scene.json" --pose-error 3 --out "$W/sim"
cp -r "$DATA/tum_fr1_xyz_3" "$W/seq"
echo '{"width_px": 640, "height_px": 480, "fx": 517.3, "fy": 516.5, "cx": 318.6, "cy": 255.3, "sensor_model": "sonar"}' > "$W/seq/camera.json"
row "camera.json: an unknown sensor model" "$BIN" run --dataset "$W/seq" --out "$W/f"
row "twin: a missing clip" "$BIN" twin "$W/nothing" --out "$W/tw"
row "twin: --noise loud" "$BIN" twin "$DATA/tum_fr1_xyz_3" --noise loud --out "$W/tw"
