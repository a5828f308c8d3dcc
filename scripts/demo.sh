#!/usr/bin/env bash
# Fresh Debian 12 machine -> a simulated trial through the whole pipeline:
# simulated balance on a pseudo-terminal -> serial driver -> SQLite -> analysis.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh
exec build/bin/siloflux demo "$@"
