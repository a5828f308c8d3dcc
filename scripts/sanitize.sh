#!/usr/bin/env bash
# Builds siloflux with sanitizers into build-<name>/ and runs the tests there.
#   bash scripts/sanitize.sh            # AddressSanitizer + UndefinedBehaviorSanitizer, all but the DEM physics
# Only what the tests need is built (the target siloflux_tests: no benchmarks).
#   bash scripts/sanitize.sh thread     # ThreadSanitizer: the acquisition tests (driver, pipeline, CLI acquisition)
set -euo pipefail
cd "$(dirname "$0")/.."
kind=${1:-address,undefined}
dir=build-$(echo "$kind" | tr ',' '-')
bash scripts/setup.sh
generator=()
command -v ninja >/dev/null 2>&1 && generator=(-G Ninja)
# -O1 and line tables only, as the sanitizers' documentation suggests: the build takes about 40 %
# less time than at -O2 -g (measured on apps/cli.cpp: 28 s against 47 s), the reports keep their
# file and line.
cmake -S . -B "$dir" "${generator[@]}" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1 -DNDEBUG" \
  -DSILOFLUX_SANITIZE="$kind"
if [ "$kind" = thread ]; then
  # The threads are the acquisition's (pty servers, the recorder, campaigns' workers); the DEM's
  # OpenMP runtime is not instrumented and is left out.
  cmake --build "$dir" --parallel "$(nproc)" --target siloflux test_driver test_pipeline test_cli
else
  cmake --build "$dir" --parallel "$(nproc)" --target siloflux_tests
fi
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1
export LSAN_OPTIONS=suppressions=$PWD/scripts/lsan.supp
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
export TSAN_OPTIONS=halt_on_error=1
cd "$dir"
if [ "$kind" = thread ]; then
  ctest --output-on-failure --parallel "$(nproc)" --timeout 1200 -R "test_driver|test_pipeline|test_cli" \
    -E "simulate:|dem run"
else
  # The DEM's packing tests and the CLI's DEM runs are long under sanitizers and run no code that
  # the DEM's other tests do not (the fills, the threads, the sort are all here); the benchmarks'
  # option test needs the benchmarks, which are not built here.
  ctest --output-on-failure --parallel "$(nproc)" --timeout 1200 \
    -E "rained-in|packed fill|simulate:|dem run|bench_options"
fi
