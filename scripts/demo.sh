#!/usr/bin/env bash
# Fresh Debian 12 machine -> a simulated trial through the whole pipeline:
# simulated balance on a pseudo-terminal -> serial driver -> SQLite -> analysis.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# A fresh build: siloflux alone (no tests, no benchmarks: scripts/test.sh builds those), an
# optimised build without debug information, each room's files compiled eight to a unit. An
# existing build/ keeps its own settings.
if [ -f build/CMakeCache.txt ]; then
  bash scripts/build.sh
else
  bash scripts/build.sh -DCMAKE_BUILD_TYPE=Release -DSILOFLUX_BUILD_TESTS=OFF -DCMAKE_UNITY_BUILD=ON
fi
exec build/bin/siloflux demo "$@"
