#!/usr/bin/env bash
# Fuzzes every reader of outside data with libFuzzer (Debian's clang, ASan + UBSan).
#   tools/fuzz.sh [SECONDS] [TARGET ...]     (default 600 s each; targets: tests/fuzz/CMakeLists.txt)
# Builds build-fuzz/ (clang, RelWithDebInfo), starts each target from its seed corpus
# tests/fuzz/corpus/<target> (new inputs go to build-fuzz/corpus/<target>, not to the repository),
# and writes crash reproducers to tests/fuzz/crashes/<target>/, which ctest replays in the normal
# build (fuzz_replay_<target>) once the bug is fixed. Prints the time each target was fuzzed (a
# finding stops it early), its executions and its new reproducers.
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_EACH="${1:-600}"
shift || true
TARGETS=("$@")
if [ ${#TARGETS[@]} -eq 0 ]; then
  TARGETS=(mesh_ply mesh_obj mesh_stl mesh_off png16 scene_json suite_json tum_depth_txt tum_groundtruth_txt tum_camera_json)
fi
if ! command -v clang++ > /dev/null || ! ls /usr/lib/llvm-*/lib/clang/*/lib/linux/libclang_rt.fuzzer-x86_64.a > /dev/null 2>&1; then
  SUDO=""; [ "$(id -u)" = 0 ] || SUDO=sudo
  $SUDO apt-get update -q && $SUDO apt-get install -y -q clang libclang-rt-14-dev
fi
cmake -S . -B build-fuzz -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DMABDI_SANITIZE=address,undefined -DMABDI_FUZZ=ON -DMABDI_BUILD_BENCH=OFF > /dev/null
cmake --build build-fuzz -j"$(nproc)" --target $(printf 'fuzz_%s ' "${TARGETS[@]}")
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1" UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
for t in "${TARGETS[@]}"; do
  mkdir -p "build-fuzz/corpus/$t" "tests/fuzz/crashes/$t"
  log="build-fuzz/fuzz_$t.log"
  before=$(ls "tests/fuzz/crashes/$t" | wc -l)
  start=$(date +%s)
  set +e
  "build-fuzz/bin/fuzz_$t" -max_total_time="$SECONDS_EACH" -timeout=10 -rss_limit_mb=4096 -print_final_stats=1 \
    -artifact_prefix="tests/fuzz/crashes/$t/" "build-fuzz/corpus/$t" "tests/fuzz/corpus/$t" > "$log" 2>&1
  rc=$?
  set -e
  took=$(($(date +%s) - start))
  runs=$(grep -a -o "stat::number_of_executed_units: *[0-9]*" "$log" | tail -1 | grep -o "[0-9]*$" || echo "?")
  found=$(($(ls "tests/fuzz/crashes/$t" | wc -l) - before))
  # libFuzzer stops at its first finding (exit 77 for a crash, 70 a timeout, 71 out of memory):
  # fix it and fuzz that target again for the full time.
  verdict="clean"
  [ "$rc" -ne 0 ] && verdict="stopped by a finding (exit $rc): see $log"
  echo "$t: $((took / 60)) min $((took % 60)) s fuzzed, $runs executions, $found new reproducer(s), $verdict"
done
