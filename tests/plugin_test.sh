#!/usr/bin/env bash
# Plugins through the command line (issue 32):
#  - isolation: a suite with append, the append round trip, a plugin that segfaults at frame 3, one
#    that loops at frame 3 and one that aborts: those three fail their own cells with the signal or
#    the time limit and the frame, every other cell is ok, index.html lists the failed ones, and no
#    temporary or lock file is left;
#  - the round trip: append through the ABI writes the built-in's PLY bytes and counts;
#  - one cell, one writer: two concurrent runs of one cell leave one complete result;
#  - a cell's key hashes the plugin's bytes: a changed .so makes its cell stale, not the others;
#  - bad input: a missing .so, a .so without the entry, a wrong ABI version, a parameter error.
# usage: plugin_test.sh MABDI_BENCH DATA_DIR PLUGIN_DIR TOOLS_DIR
set -u
BIN="$1"; DATA="$2"; PLUGINS="$3"; TOOLS="$4"
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
fail() { echo "FAIL: $*"; exit 1; }
expect_exit() {
  local want="$1" log="$2"; shift 2
  "$@" > "$log" 2>&1
  local got=$?
  [ "$got" = "$want" ] || fail "exit status $got, expected $want, from: $* -- $(cat "$log")"
}
no_strays() {  # no temporary and no lock file under $1
  local left
  left=$(find "$1" \( -name '*.tmp*' -o -name '*.lock' -o -name '.locks' \) | head -5)
  [ -z "$left" ] || fail "left behind: $left"
}

cp "$DATA/tiny_scene.json" "$OUT/scene.json"
cat > "$OUT/suite.json" <<EOF
{"name": "plugins", "plugins": ["$PLUGINS/libmabdi_faulty.so", "$PLUGINS/libmabdi_append_abi.so"],
 "quality": {"max_samples": 2000, "max_reference": 2000},
 "methods": {"append": {}, "append_abi": {}, "segfault_at": {"frame": 3}, "loop_at": {"frame": 3}, "abort_at": {"frame": 1}},
 "runs": [{"name": "r", "scene": "scene.json", "frames": 5, "noise": "kinect", "seed": 3}]}
EOF

# Isolation: plugin methods' cells in their own processes by default; --cell-timeout kills the loop.
expect_exit 1 "$OUT/log" "$BIN" run "$OUT/suite.json" --out "$OUT/iso" --cell-timeout 15
/usr/bin/python3 - "$OUT/iso" <<'PY' || fail "isolation: $(cat "$OUT/log")"
import json, sys, glob, os
d = sys.argv[1]
cells = {}
for f in glob.glob(os.path.join(d, "cells", "*.json")):
    c = json.load(open(f))
    cells[c["label"]] = c
assert set(cells) == {"append", "append_abi", "segfault_at", "loop_at", "abort_at"}, sorted(cells)
for ok in ("append", "append_abi"):
    assert cells[ok]["status"] == "ok", (ok, cells[ok]["error"])
e = cells["segfault_at"]["error"]
assert cells["segfault_at"]["status"] == "failed" and "in frame 3 (frames 0-2 integrated)" in e, e
# Under the sanitizers (.ci/run's build-asan) UBSan or ASan catches the store first and ends the
# process with a status or an abort after its report, which the error quotes.
assert ("killed by signal 11 (SIGSEGV)" in e) or ("sanitizer report" in e and ("SEGV" in e or "null pointer" in e)), e
e = cells["loop_at"]["error"]
assert cells["loop_at"]["status"] == "failed" and "timed out" in e and "--cell-timeout" in e and "in frame 3" in e, e
e = cells["abort_at"]["error"]
assert "SIGABRT" in e and "in frame 1 (frames 0-0 integrated)" in e, e
html = open(os.path.join(d, "index.html")).read()
assert "Cells that did not finish (3)" in html, "index.html does not list the 3 failed cells"
for label in ("segfault_at", "loop_at", "abort_at"):
    assert f"<b>r {label}</b>" in html, label
s = json.load(open(os.path.join(d, "summary.json")))
m = s["runs"][0]["methods"]
assert m["append"]["status"] == "ok" and m["loop_at"]["status"] == "failed", m
PY
grep -q "segfault_at: failed (own process" "$OUT/log" || fail "no line for the isolated cell: $(cat "$OUT/log")"
no_strays "$OUT/iso"

# The round trip: the built-in's PLY bytes, and its counts frame by frame.
cmp -s "$OUT/iso/r/append.ply" "$OUT/iso/r/append_abi.ply" || fail "append_abi.ply differs from append.ply"
/usr/bin/python3 - "$OUT/iso/r/report.json" <<'PY' || fail "round trip counts differ"
import json, sys
m = json.load(open(sys.argv[1]))["methods"]
a, b = m["append"]["frames"], m["append_abi"]["frames"]
assert len(a) == len(b) == 5
for x, y in zip(a, b):
    for k in ("vertices", "faces", "map_bytes", "index_bytes"):
        assert x[k] == y[k], (x["frame"], k, x[k], y[k])
PY

# One cell, one writer: two runs of the same cell at once (a longer run, so that they overlap).
sed -e 's/"frames": 5/"frames": 60/' "$OUT/suite.json" > "$OUT/long.json"
ID=$("$BIN" cells "$OUT/long.json" | awk '$4 == "append" {print $2}')
[ -n "$ID" ] || fail "no cell id for append"
"$BIN" run "$OUT/long.json" --out "$OUT/twice" --cell "$ID" --no-plots > "$OUT/a.log" 2>&1 &
A=$!
"$BIN" run "$OUT/long.json" --out "$OUT/twice" --cell "$ID" --no-plots > "$OUT/b.log" 2>&1 &
B=$!
wait $A || fail "first run: $(cat "$OUT/a.log")"
wait $B || fail "second run: $(cat "$OUT/b.log")"
/usr/bin/python3 -c "import json,sys; c=json.load(open(sys.argv[1])); assert c['status']=='ok' and len(c['method']['frames'])==60, c['status']" \
  "$OUT/twice/cells/$ID.json" || fail "the cell's result is not whole"
[ "$(ls "$OUT/twice/cells" | wc -l)" = 1 ] || fail "more than one file in cells/: $(ls -a "$OUT/twice/cells")"
cat "$OUT/a.log" "$OUT/b.log" | grep -Eq "waiting|finished by the other process|skipped \(finished" ||
  fail "neither run saw the other: $(cat "$OUT/a.log" "$OUT/b.log")"
no_strays "$OUT/twice"

# A cell's key hashes its plugin's bytes: change the .so, and only its cell is stale.
cp "$PLUGINS/libmabdi_append_abi.so" "$OUT/libmabdi_copy.so"
cat > "$OUT/copy.json" <<EOF
{"name": "copy", "plugins": ["libmabdi_copy.so"], "render": {"enabled": false}, "quality": {"enabled": false},
 "methods": {"append": {}, "append_abi": {}}, "runs": [{"name": "r", "scene": "scene.json", "frames": 2}]}
EOF
expect_exit 0 "$OUT/log" "$BIN" run "$OUT/copy.json" --out "$OUT/copy" --no-plots
"$BIN" cells "$OUT/copy.json" --out "$OUT/copy" > "$OUT/cells.txt" 2>&1
[ "$(grep -c finished "$OUT/cells.txt")" = 2 ] || fail "after the run: $(cat "$OUT/cells.txt")"
printf 'x' >> "$OUT/libmabdi_copy.so"  # still loads: bytes past the ELF's end
"$BIN" cells "$OUT/copy.json" --out "$OUT/copy" > "$OUT/cells.txt" 2>&1
grep -q "append_abi  stale" "$OUT/cells.txt" && grep -q "append  finished" "$OUT/cells.txt" ||
  fail "a changed plugin: $(cat "$OUT/cells.txt")"

# Bad input: exit 2 and a message that names the file and what was expected.
expect_exit 2 "$OUT/err" "$BIN" run "$OUT/suite.json" --out "$OUT/bad" --plugin "$OUT/nope.so"
grep -q "nope.so: plugin not found" "$OUT/err" || fail "missing .so: $(cat "$OUT/err")"
expect_exit 2 "$OUT/err" "$BIN" run "$OUT/suite.json" --out "$OUT/bad" --plugin "$PLUGINS/libmabdi_no_entry.so"
grep -q "libmabdi_no_entry.so: no symbol 'mabdi_bench_plugin'" "$OUT/err" || fail "no entry: $(cat "$OUT/err")"
expect_exit 2 "$OUT/err" "$BIN" run "$OUT/suite.json" --out "$OUT/bad" --plugin "$PLUGINS/libmabdi_wrong_abi.so"
grep -q "ABI version is 2, this mabdi-bench knows ABI version 1" "$OUT/err" || fail "wrong ABI: $(cat "$OUT/err")"
sed -e 's/"segfault_at": {"frame": 3}/"segfault_at": {"frame": -2}/' "$OUT/suite.json" > "$OUT/badparam.json"
expect_exit 2 "$OUT/err" "$BIN" run "$OUT/badparam.json" --out "$OUT/bad"
grep -q "methods.segfault_at: field 'frame': got -2 (number); expected a value >= 0" "$OUT/err" || fail "schema error: $(cat "$OUT/err")"
sed -e 's/"plugins": \[/"plugins": ["missing_plugin_name", /' "$OUT/suite.json" > "$OUT/badlist.json"
expect_exit 2 "$OUT/err" "$BIN" run "$OUT/badlist.json" --out "$OUT/bad"
grep -q "badlist.json: plugins\[0\]: missing_plugin_name: plugin not found" "$OUT/err" || fail "suite plugin list: $(cat "$OUT/err")"
[ ! -e "$OUT/bad" ] || fail "a refused run wrote $OUT/bad"
# The plugin's own check (create): that cell fails, the others run.
sed -e 's/"segfault_at": {"frame": 3}/"segfault_at": {"frame": 200000}/' "$OUT/suite.json" > "$OUT/create.json"
expect_exit 1 "$OUT/log" "$BIN" run "$OUT/create.json" --out "$OUT/create" --methods append,segfault_at --no-plots
grep -q "refused its parameters: frame 200000 is past any run; expected at most 100000" "$OUT/create/cells/"*.json ||
  fail "create error: $(cat "$OUT/log")"

# methods: the plugin's parameters from its schema.
"$BIN" methods segfault_at --plugin "$PLUGINS/libmabdi_faulty.so" > "$OUT/m.txt" 2>&1 || fail "methods: $(cat "$OUT/m.txt")"
grep -q "frame = 3  (integer >= 0) the frame that fails" "$OUT/m.txt" || fail "methods: $(cat "$OUT/m.txt")"
/usr/bin/python3 "$TOOLS/validate_outputs.py" "$OUT/iso" > "$OUT/v" 2>&1 || fail "bad files: $(cat "$OUT/v")"
echo "PASS"
