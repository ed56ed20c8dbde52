#!/usr/bin/env bash
# A real one-node Slurm cluster on localhost, started by this test as its own processes
# (tools/local_slurm.sh: munged, slurmctld, slurmd; a slurm.conf written into a temporary folder:
# proctrack/linuxproc, task/none, no accounting, its own ports, socket and state folders), runs a
# grid of the tiny suite through `mabdi-bench slurm`. Checks:
#   - the merge job's summary holds the same counts as a local run of the same grid, and
#     `mabdi-bench compare` says that no count differs;
#   - a failed task (a run whose scene does not exist) shows as failed cells in the merge;
#   - a second `slurm` after a cell's result is lost submits only that cell, and the merge is
#     whole again.
# Stops the daemons it started by their pids and removes its folder. Never skipped: a missing
# daemon is a failure (tools/bootstrap.sh installs slurm-wlm and munge).
# usage: slurm_test.sh MABDI_BENCH DATA_DIR
set -euo pipefail
BIN=$1
DATA=$2
TOOLS="$(cd "$(dirname "$0")/../tools" && pwd)"
for c in munged slurmctld slurmd sbatch squeue sinfo scontrol; do
  command -v "$c" >/dev/null || { echo "FAIL: $c is not installed (tools/bootstrap.sh installs slurm-wlm and munge)"; exit 1; }
done
T=$(mktemp -d -t mabdi_slurm.XXXXXX)
cleanup() {
  local rc=$?
  "$TOOLS/local_slurm.sh" stop "$T/cluster_state" || true
  if [ $rc -ne 0 ]; then
    echo "--- logs ($T) ---"
    tail -n 30 "$T"/cluster_state/log/* 2>/dev/null || true
    find "$T" -name '*.log' -path '*slurm/sub-*' -exec sh -c 'echo "== $1"; tail -n 20 "$1"' _ {} \; 2>/dev/null || true
  fi
  rm -rf "$T"
  [ -n "$FAILED" ] && echo "FAIL: $FAILED"
  exit $rc
}
trap cleanup EXIT
FAILED=""
fail() { FAILED="$*"; echo "FAIL: $*"; exit 1; }
line=$("$TOOLS/local_slurm.sh" start "$T/cluster_state") || fail "the cluster did not start"
echo "cluster up: $line"
export SLURM_CONF="$T/cluster_state/slurm.conf"

# The grid: the tiny scene, MABDI at two thresholds, the TSDF at two voxel sizes, append; two
# repetitions; and a run whose scene does not exist (its tasks fail).
cat > "$T/grid.json" <<JSON
{"name": "tiny_grid", "repetitions": 2, "render": {"width_px": 160, "height_px": 120},
 "methods": {"mabdi": {"units": "zbuffer", "classify.threshold_zbuf": [0.005, 0.02]}, "append": {},
             "tsdf": {"voxel_size_m": [0.04, 0.08], "extract_every": 2}},
 "runs": [{"name": "noisy", "scene": "$DATA/tiny_scene.json", "frames": 3, "noise": "kinect", "seed": 3},
          {"name": "broken", "scene": "$T/no_such_scene.json", "frames": 2, "repetitions": 1}]}
JSON
NCELLS=$("$BIN" cells "$T/grid.json" | wc -l)
[ "$NCELLS" -eq 15 ] || fail "expected 15 cells (2 x 5 + 5), got $NCELLS"

wait_merge() {  # $1: submission folder; waits until its merge job has ended (a busy controller may
                # not answer at once: a failed query is asked again)
  local job state=""
  job=$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["merge_job"])' "$1/jobs.json")
  for _ in $(seq 3000); do
    state=$(scontrol show job "$job" 2>/dev/null | grep -o 'JobState=[A-Z_]*' | cut -d= -f2 || true)
    case "$state" in COMPLETED|FAILED|CANCELLED|TIMEOUT|NODE_FAIL|OUT_OF_MEMORY) break ;; esac
    sleep 0.2
  done
  case "$state" in COMPLETED|FAILED) ;; *) fail "merge job $job did not end within 600 s (state '$state'): $(squeue 2>&1)" ;; esac
  echo "merge job $job: $state (the merge exits 1 while a cell is not ok: here the broken run's)"
}

OUT="$T/cluster"
"$BIN" slurm "$T/grid.json" --out "$OUT" --max-parallel 2 --time 10 | tee "$T/submit1.txt"
grep -q "15 to run" "$T/submit1.txt" || fail "the first submission should run all 15 cells"
grep -q "submitted array job" "$T/submit1.txt" || fail "no array job submitted"
wait_merge "$OUT/slurm/sub-1"
[ -f "$OUT/summary.json" ] || fail "the merge job wrote no summary.json"
[ -f "$OUT/index.html" ] || fail "the merge job wrote no index.html"

"$BIN" run "$T/grid.json" --out "$T/local" --no-plots > "$T/local.txt" || true
/usr/bin/python3 - "$T/local/summary.json" "$OUT/summary.json" <<'PY'
import json, sys
def counts(p):
    s = json.load(open(p))
    return {(r["name"], m): (v.get("faces"), v.get("vertices"), v.get("voxels"), v.get("status"))
            for r in s["runs"] for m, v in r["methods"].items()}
a, b = counts(sys.argv[1]), counts(sys.argv[2])
assert len(a) == 15, f"local summary holds {len(a)} cells"
assert a == b, "local and cluster counts differ:\n" + "\n".join(f"{k}: {a.get(k)} vs {b.get(k)}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k))
failed = [k for k, v in b.items() if v[3] != "ok"]
assert sorted(failed) == sorted(k for k in b if k[0] == "broken"), f"failed cells: {failed}"
print(f"local == cluster: {len(a)} cells, {len(failed)} failed (the broken run's), counts identical")
PY
"$BIN" compare "$T/local" "$OUT" > "$T/compare.txt" || fail "compare local cluster: exit $? ($(tail -n 2 "$T/compare.txt"))"
grep -q " 0 counts differ" "$T/compare.txt" || fail "compare did not report 0 differing counts: $(tail -n 2 "$T/compare.txt")"
echo "compare: $(tail -n 1 "$T/compare.txt")"

# A lost result: the second submission runs that cell (and the broken run's 5 again) only.
ID=$("$BIN" cells "$T/grid.json" | awk '$3 == "noisy+rep=1" && $4 == "append" {print $2}')
[ -n "$ID" ] || fail "no cell for noisy+rep=1 append"
rm "$OUT/cells/$ID.json"
"$BIN" slurm "$T/grid.json" --out "$OUT" --max-parallel 2 --time 10 | tee "$T/submit2.txt"
grep -q "6 to run, 9 skipped" "$T/submit2.txt" || fail "the second submission should run 6 cells and skip 9"
[ "$(wc -l < "$OUT/slurm/sub-2/tasks.txt")" -eq 6 ] || fail "sub-2/tasks.txt should list 6 cells"
grep -q "$ID" "$OUT/slurm/sub-2/tasks.txt" || fail "the lost cell is not resubmitted"
wait_merge "$OUT/slurm/sub-2"
/usr/bin/python3 - "$T/local/summary.json" "$OUT/summary.json" <<'PY'
import json, sys
def counts(p):
    s = json.load(open(p))
    return {(r["name"], m): (v.get("faces"), v.get("vertices"), v.get("status")) for r in s["runs"] for m, v in r["methods"].items()}
assert counts(sys.argv[1]) == counts(sys.argv[2]), "after the resubmission the counts differ"
print("resubmitted the lost cell only: merged counts equal the local run again")
PY
echo "PASS"
