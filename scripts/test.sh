#!/usr/bin/env bash
# Fresh Debian 12 machine -> the full test suite (unit, integration on pseudo-terminals).
#   bash scripts/test.sh                 # warnings as errors, RelWithDebInfo
#   bash scripts/test.sh CMAKE_ARGS...   # these configure arguments instead (CI's build type)
# CI (.ci/run) runs this same script for its build and tests, with its own build flags, and:
#   SILOFLUX_SETUP_DONE=1 the packages are known to be installed (CI ran setup.sh already)
#   SILOFLUX_AFTER_BUILD  a command run once the build is done, before the tests (CI starts
#                         clang-tidy there, beside the tests)
set -euo pipefail
cd "$(dirname "$0")/.."
[ "${SILOFLUX_SETUP_DONE:-}" = 1 ] || bash scripts/setup.sh test
cmake_args=("$@")
[ $# -gt 0 ] || cmake_args=(-DSILOFLUX_WERROR=ON)
# The tests are built whatever build/ had (scripts/demo.sh builds siloflux alone).
cmake_args+=(-DSILOFLUX_BUILD_TESTS=ON)
t0=$SECONDS
bash scripts/build.sh "${cmake_args[@]}"
echo "test: build took $((SECONDS - t0)) s"
if [ -n "${SILOFLUX_AFTER_BUILD:-}" ]; then eval "$SILOFLUX_AFTER_BUILD"; fi
t0=$SECONDS
cd build
ctest --output-on-failure --parallel "$(nproc)" --timeout 600
echo "test: the tests took $((SECONDS - t0)) s"
