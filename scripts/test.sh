#!/usr/bin/env bash
# Fresh Debian 12 machine -> the full test suite (unit, integration on pseudo-terminals).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh -DSILOFLUX_WERROR=ON
cd build
ctest --output-on-failure --parallel "$(nproc)" --timeout 600
