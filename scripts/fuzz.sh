#!/usr/bin/env bash
# Builds the libFuzzer targets with clang 14 (ASan + UBSan) into build-fuzz/ and runs each for
# SECONDS (default 30; CI's setting), as many at once as there are cores (each fuzzer is one
# process on one core, so each still gets SECONDS of a core). A crash is saved under build-fuzz/crashes/ and fails the
# run: turn it into a regression test (docs/reliability.md).
#   bash scripts/fuzz.sh            # 30 s per target
#   bash scripts/fuzz.sh 600        # ten minutes per target
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-30}
step=${2:-all}  # build, run or all (CI builds beside the sanitizer tests, then runs)
case "$seconds" in ''|*[!0-9]*) echo "fuzz: SECONDS must be a whole number, not '$seconds'" >&2; exit 2;; esac
case "$step" in build|run|all) ;; *) echo "fuzz: STEP is build, run or all, not '$step'" >&2; exit 2;; esac
targets=(fuzz_line fuzz_capture fuzz_csv fuzz_scenario)
if [ "$step" != run ]; then
  [ "${SILOFLUX_SETUP_DONE:-}" = 1 ] || bash scripts/setup.sh test  # (CI has run it already)
  generator=()
  command -v ninja >/dev/null 2>&1 && generator=(-G Ninja)
  # -O1 with line tables, as libFuzzer's documentation builds its targets: the scenario fuzzer
  # links the pipeline room with all it uses, and -O1 -g1 compiles that faster than -O2 -g.
  CXX=clang++-14 cmake -S . -B build-fuzz "${generator[@]}" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1 -DNDEBUG" \
    -DSILOFLUX_FUZZ=ON -DSILOFLUX_SANITIZE=address,undefined -DSILOFLUX_BUILD_TESTS=OFF \
    -DCMAKE_UNITY_BUILD=ON  # (a third less compile time, as in scripts/sanitize.sh)
  cmake --build build-fuzz --parallel "$(nproc)" --target "${targets[@]}"
fi
[ "$step" = build ] && exit 0
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1
export LSAN_OPTIONS=suppressions=$PWD/scripts/lsan.supp
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
mkdir -p build-fuzz/crashes
fuzz_one() {
  local t=$1 name=${1#fuzz_}
  local corpus=build-fuzz/corpus/$name
  mkdir -p "$corpus"
  cp -n tests/fuzz/corpus/"$name"/* "$corpus"/ 2>/dev/null || true
  build-fuzz/bin/"$t" "$corpus" -max_total_time="$seconds" -max_len=8192 -timeout=10 -rss_limit_mb=2048 \
    -artifact_prefix=build-fuzz/crashes/"$name"- -print_final_stats=1 2> build-fuzz/"$t".log
}
for t in "${targets[@]}"; do
  while [ "$(jobs -rp | wc -l)" -ge "$(nproc)" ]; do wait -n || true; done
  echo "fuzz: $t for $seconds s"
  rm -f build-fuzz/"$t".rc
  (if fuzz_one "$t"; then echo 0; else echo 1; fi > build-fuzz/"$t".rc) &
done
wait
status=0
for t in "${targets[@]}"; do
  if [ "$(cat build-fuzz/"$t".rc 2>/dev/null)" != 0 ]; then
    echo "fuzz: $t FOUND A CRASH; see build-fuzz/$t.log and build-fuzz/crashes/" >&2
    tail -40 build-fuzz/"$t".log >&2
    status=1
  else
    echo "fuzz: $t: $(grep -E "stat::number_of_executed_units|stat::peak_rss_mb" build-fuzz/"$t".log | tr '\n' ' ')"
  fi
done
exit $status
