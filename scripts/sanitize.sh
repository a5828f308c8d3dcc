#!/usr/bin/env bash
# Builds siloflux with sanitizers into build-<name>/ and runs the tests there.
#   bash scripts/sanitize.sh            # AddressSanitizer + UndefinedBehaviorSanitizer, all but the DEM physics
# Only what the tests need is built (the target siloflux_tests: no benchmarks).
#   bash scripts/sanitize.sh thread     # ThreadSanitizer: the acquisition tests (driver, pipeline, CLI acquisition)
set -euo pipefail
cd "$(dirname "$0")/.."
kind=${1:-address,undefined}
step=${2:-all}  # build, test or all (CI builds first, then fuzzes' build beside the tests)
case "$step" in build|test|all) ;; *) echo "sanitize: STEP is build, test or all, not '$step'" >&2; exit 2;; esac
dir=build-$(echo "$kind" | tr ',' '-')
if [ "$step" != test ]; then
  [ "${SILOFLUX_SETUP_DONE:-}" = 1 ] || bash scripts/setup.sh test  # (CI has run it already)
  generator=()
  command -v ninja >/dev/null 2>&1 && generator=(-G Ninja)
  # -O0 and line tables only: instrumented template code compiles in half the time of -O1 (measured
  # on apps/cmd_db.cpp: 83 s against 180 s), the reports keep their file and line. The numeric
  # rooms (analysis/, sim/), where the long tests compute, are built at -O2 on top.
  # A unity build (each room's files compiled eight to a unit, the headers parsed once for them):
  # a third less time (measured: 319 s against 214 s on two cores). The clang-tidy configure
  # compiles every file on its own, so a file that leans on another's includes is still found.
  cmake -S . -B "$dir" "${generator[@]}" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O0 -g1 -DNDEBUG" \
    -DSILOFLUX_NUMERIC_OPT=-O2 -DSILOFLUX_SANITIZE="$kind" -DCMAKE_UNITY_BUILD=ON
  if [ "$kind" = thread ]; then
    # The threads are the acquisition's (pty servers, the recorder, campaigns' workers); the DEM's
    # OpenMP runtime is not instrumented and is left out.
    cmake --build "$dir" --parallel "$(nproc)" --target siloflux test_driver test_pipeline test_cli
  else
    cmake --build "$dir" --parallel "$(nproc)" --target siloflux_tests
  fi
fi
[ "$step" = build ] && exit 0
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1
export LSAN_OPTIONS=suppressions=$PWD/scripts/lsan.supp
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
export TSAN_OPTIONS=halt_on_error=1
cd "$dir"
if [ "$kind" = thread ]; then
  ctest --output-on-failure --parallel "$(nproc)" --timeout 1200 -R "test_driver|test_pipeline|test_cli" \
    -E "simulate:|dem run"
else
  # Left out here, and run by the release suite: the DEM's two packing tests, its three longest
  # thread-identity runs (same seed on 1-3 threads, twice; the sorted discharge: 370 s of the
  # 650 s this stage took with them) and the CLI's `dem run`. They run no code that the DEM tests
  # kept here do not: the fills (a small packed one), the threads' ranges and crossing pairs, the
  # team shrinking and growing, the sort and its histories. The benchmarks' option test needs the
  # benchmarks, which are not built here. The LIGGGHTS campaign's round trip spends its time in
  # LIGGGHTS (not instrumented) and the mini-DEM's campaign (run by test_sim_campaign here); the
  # export and import code it runs is run here by the campaign's bad-input test and the fake runs.
  # The dashboard in Chromium spends its time in the browser and in a `simulate` (the DEM: 25 s
  # under the sanitizers for its 250 grains); the server's handlers it calls, the live stream
  # and the pictures included, are run here by test_serve. The DEM's choice of sort axis by the
  # bed's shape (two fills of 600 grains: 68 s here) is a decision, not memory; the sort itself
  # runs here in the shear-history test.
  ctest --output-on-failure --parallel "$(nproc)" --timeout 1200 \
    -E "rained-in|a packed fill:|same seed|sorted in either|the sort takes the cell order|simulate:|dem run|bench_options|run by run-local.sh|dashboard_in_chromium"
fi
