#!/usr/bin/env bash
# Interrupted runs (issue 18):
#  - SIGKILL at random points of the tiny suite, KILLS times (default 20): every file left must be
#    complete and valid (tools/validate_outputs.py), since every file goes through a temporary
#    name and a rename;
#  - SIGKILL after the first run's cells are written: the rerun runs only the others, and the
#    counts equal an uninterrupted run's;
#  - SIGINT during the second run of a suite: exit status 130, the first run complete, the second
#    marked interrupted with the frames it integrated, every report valid.
set -u
BIN="$1"; DATA="$2"; TOOLS="$3"; KILLS="${4:-20}"
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

files=0
for i in $(seq 1 "$KILLS"); do
  d="$OUT/kill$i"
  "$BIN" run "$DATA/tiny_suite.json" --out "$d" > /dev/null 2>&1 &
  pid=$!
  # Spread the kills over the suite's run (about 3 s here): 0 to 3 s.
  sleep "$((RANDOM % 3)).$((RANDOM % 10))"
  kill -KILL "$pid" 2> /dev/null
  wait "$pid" 2> /dev/null
  sleep 0.3  # a plotter child may still be renaming its last picture
  [ -d "$d" ] || continue
  /usr/bin/python3 "$TOOLS/validate_outputs.py" "$d" > "$OUT/v" 2>&1 || fail "kill $i left bad files: $(cat "$OUT/v")"
  files=$((files + $(sed -n 's/^checked \([0-9]*\) files.*/\1/p' "$OUT/v")))
done
echo "SIGKILL: $KILLS kills, $files files checked, all complete"

# Resume: SIGKILL once the first run's 4 cells are written (the second run is 200 frames); the
# rerun skips those 4, runs the other 4, and its counts equal an uninterrupted run's.
sed -e 's#"frames": 5, "noise": "kinect"#"frames": 200, "noise": "kinect"#' \
    -e "s#\"tiny_scene.json\"#\"$DATA/tiny_scene.json\"#g" "$DATA/tiny_suite.json" > "$OUT/resume_suite.json"
"$BIN" run "$OUT/resume_suite.json" --out "$OUT/resume" --no-plots --no-render > /dev/null 2>&1 &
pid=$!
for _ in $(seq 1 600); do
  [ "$(ls "$OUT/resume/cells" 2>/dev/null | wc -l)" -ge 4 ] && break
  sleep 0.02
done
kill -KILL "$pid" 2> /dev/null
wait "$pid" 2> /dev/null
[ "$(ls "$OUT/resume/cells" | wc -l)" -eq 4 ] || fail "resume: expected 4 cell files at the kill, found $(ls "$OUT/resume/cells" | wc -l)"
"$BIN" run "$OUT/resume_suite.json" --out "$OUT/resume" --no-plots --no-render > "$OUT/resume.log" 2>&1 || fail "resume: $(tail -3 "$OUT/resume.log")"
grep -q "8 selected, 4 skipped (finished with the same key; --force runs them again), 4 to run" "$OUT/resume.log" ||
  fail "resume did not skip the 4 finished cells: $(head -1 "$OUT/resume.log")"
"$BIN" run "$OUT/resume_suite.json" --out "$OUT/whole" --no-plots --no-render > /dev/null 2>&1 || fail "uninterrupted run failed"
"$BIN" compare "$OUT/whole" "$OUT/resume" > "$OUT/cmp.log" 2>&1 || fail "resumed counts differ: $(grep DIFFERS "$OUT/cmp.log")"
grep -q "8 cells matched, 0 unmatched; 0 counts differ" "$OUT/cmp.log" || fail "resume compare: $(tail -1 "$OUT/cmp.log")"
echo "resume: killed with 4 of 8 cells written; the rerun skipped 4 and ran 4; counts equal an uninterrupted run"

# SIGINT in the middle of the second run (the first run is 4 frames, the second 2,000).
sed -e 's#"frames": 5, "noise": "kinect"#"frames": 2000, "noise": "kinect"#' \
    -e "s#\"tiny_scene.json\"#\"$DATA/tiny_scene.json\"#g" "$DATA/tiny_suite.json" > "$OUT/long_suite.json"
"$BIN" run "$OUT/long_suite.json" --out "$OUT/int" --no-plots > "$OUT/int.log" 2>&1 &
pid=$!
for _ in $(seq 1 300); do  # the first run's 4 cells written
  [ "$(ls "$OUT/int/cells" 2>/dev/null | wc -l)" -ge 4 ] && break
  sleep 0.05
done
sleep 0.5
kill -INT "$pid"
wait "$pid"
rc=$?
[ "$rc" = 130 ] || fail "SIGINT: exit status $rc, expected 130: $(tail -5 "$OUT/int.log")"
/usr/bin/python3 - "$OUT/int" <<'PY' || fail "SIGINT: $(cat "$OUT/int.log" | tail -3)"
import json, sys
d = sys.argv[1]
s = json.load(open(d + "/summary.json"))
st = {r["name"]: r["status"] for r in s["runs"]}
assert st == {"static": "ok", "noisy": "interrupted"}, st
assert s["interrupted_by_signal"] == 2
r = json.load(open(d + "/noisy/report.json"))
assert r["status"] == "interrupted", r["status"]
n = r["run"]["frames_read"]
assert 0 < n < 2000, n
for label, m in r["methods"].items():
    assert m["status"] == "interrupted", (label, m["status"])
    assert len(m["frames"]) == n, (label, len(m["frames"]), n)
    assert "interrupted by signal 2" in m["error"], m["error"]
print("SIGINT: run 'noisy' interrupted after %d of 2,000 frames, %d methods kept their frames" % (n, len(r["methods"])))
PY
/usr/bin/python3 "$TOOLS/validate_outputs.py" "$OUT/int" > "$OUT/v" || fail "SIGINT left bad files: $(cat "$OUT/v")"
echo "kill_test: all checks passed"
