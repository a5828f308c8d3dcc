#!/usr/bin/env bash
# Installs every Debian 12 package siloflux needs to build, test and run.
# Idempotent: does nothing when all packages are present. Needs root (or sudo).
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config
  libboost-dev            # Boost.Asio (header-only in Boost 1.74)
  libsqlite3-dev sqlite3 libsqlitecpp-dev
  libeigen3-dev libfmt-dev libspdlog-dev libcli11-dev nlohmann-json3-dev
  catch2                  # Catch2 v2.13
  libplplot-dev plplot-driver-cairo
  liggghts                # DEM runs beyond the mini-DEM, and the CI round trip (docs/simulation.md)
  clang-14 libclang-rt-14-dev   # the libFuzzer targets (scripts/fuzz.sh)
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#packages[@]} packages are installed"
  exit 0
fi

sudo=""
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
