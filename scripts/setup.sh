#!/usr/bin/env bash
# Installs the Debian 12 packages siloflux needs, and the dashboard's npm packages
# (web/package-lock.json) into web/node_modules.
#   bash scripts/setup.sh          # what building siloflux and running it need (the demo's)
#   bash scripts/setup.sh test     # and what the tests, the lint and the fuzzers need (CI's)
#   bash scripts/setup.sh slurm    # and Slurm with munge, for bench/slurm_campaign.sh
# Idempotent: does nothing when all are present. Needs root (or sudo) for the Debian packages.
set -euo pipefail
cd "$(dirname "$0")/.."
extra=${1:-}
case "$extra" in ''|test|slurm) ;; *) echo "setup: say nothing, 'test' or 'slurm', not '$extra'" >&2; exit 2;; esac

# To build and run: the compiler, the libraries, and the figures' fonts.
packages=(
  build-essential cmake ninja-build pkg-config
  libboost-dev            # Boost.Asio (header-only in Boost 1.74)
  libsqlite3-dev sqlite3 libsqlitecpp-dev
  libssl-dev              # SHA-256 of imported files (OpenSSL's libcrypto)
  libeigen3-dev libfmt-dev libspdlog-dev libcli11-dev nlohmann-json3-dev
  libplplot-dev plplot-driver-cairo fonts-dejavu-core  # the figures, their Unicode text
  zlib1g-dev              # the CRC of the figures' PNG resolution chunk
)
# To test: what only the tests, the lint and the fuzzers use (most of the download: Chromium,
# clang, LIGGGHTS with MPI, VTK).
test_packages=(
  catch2                  # Catch2 v2.13, the test suite's
  liggghts                # DEM runs beyond the mini-DEM, and the CI round trip (docs/simulation.md)
  clang-14 libclang-rt-14-dev   # the libFuzzer targets (scripts/fuzz.sh)
  libomp-14-dev           # OpenMP for clang 14 (the DEM's threads; required, as with GCC)
  clang-format-14 clang-tidy-14  # the format and lint checks (scripts/lint.sh)
  chromium                # the dashboard's browser tests (tests/web), headless
  python3-vtk9            # an independent reader of the DEM's ParaView files (tests)
  jq                      # bench/clock_coverage.sh reads the JSON of its runs
  faketime                # the system clock stepped under a recording (tests: times run on the monotonic clock)
)
if [ "$extra" = test ] || [ "$extra" = slurm ]; then packages+=("${test_packages[@]}"); fi
# A one-node Slurm for the cluster bench (bench/slurm_campaign.sh): not needed otherwise.
if [ "$extra" = slurm ]; then packages+=(slurm-wlm munge); fi
# Node.js and npm build the dashboard (web/). A machine that has them from elsewhere (e.g.
# NodeSource) keeps them; otherwise Debian's.
if ! command -v npm >/dev/null 2>&1; then packages+=(nodejs npm); fi

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

install_debian() {
  if [ ${#missing[@]} -eq 0 ]; then
    echo "setup: all ${#packages[@]} Debian packages are installed"
    return 0
  fi
  local sudo=""
  if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null 2>&1; then sudo="sudo"; else
      echo "setup: these packages are missing and I am not root: ${missing[*]}" >&2
      exit 1
    fi
  fi
  echo "setup: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  $sudo apt-get update -qq
  $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
}

# The dashboard's packages, exactly as locked; again only when the lock file changed.
install_npm() {
  local stamp=web/node_modules/.siloflux-lock
  if [ -f "$stamp" ] && cmp -s web/package-lock.json "$stamp"; then
    echo "setup: web/node_modules is up to date"
    return 0
  fi
  echo "setup: npm ci in web/"
  (cd web && npm ci --no-audit --no-fund --loglevel=error)
  cp web/package-lock.json "$stamp"
}

install_debian
install_npm
