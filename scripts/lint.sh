#!/usr/bin/env bash
# The style checks CI runs.
#   bash scripts/lint.sh format    # clang-format-14 on every C++ file: fails on any change it wants
#   bash scripts/lint.sh tidy      # clang-tidy-14 (.clang-tidy) on every translation unit
#   bash scripts/lint.sh           # both
# Fix formatting with: clang-format-14 -i $(git ls-files '*.cpp' '*.hpp')
# tidy configures build-tidy/ with clang 14 (compile_commands.json only, nothing is built), so
# GCC-only flags never reach it; the fuzz targets are configured too, so their files are checked.
set -euo pipefail
cd "$(dirname "$0")/.."
what=${1:-all}
case "$what" in format|tidy|all) ;; *) echo "lint: say format, tidy or nothing, not '$what'" >&2; exit 2;; esac
jobs=${LINT_JOBS:-$(nproc)}

if [ "$what" != tidy ]; then
  # The repository's files and any new ones not yet added (build trees are ignored).
  mapfile -t files < <(git ls-files --cached --others --exclude-standard '*.cpp' '*.hpp' |
    sort -u | while read -r f; do [ -f "$f" ] && echo "$f"; done)
  if ! clang-format-14 --dry-run --Werror "${files[@]}"; then
    echo "lint: the files above are not formatted: clang-format-14 -i FILE" >&2
    exit 1
  fi
  echo "lint: ${#files[@]} files formatted"
fi

if [ "$what" != format ]; then
  generator=()
  command -v ninja >/dev/null 2>&1 && generator=(-G Ninja)
  CXX=clang++-14 cmake -S . -B build-tidy "${generator[@]}" -DCMAKE_BUILD_TYPE=Debug \
    -DCMAKE_EXPORT_COMPILE_COMMANDS=ON -DSILOFLUX_FUZZ=ON -DSILOFLUX_WEB=OFF >/dev/null
  # Every translation unit of the project (not CMake's own checks), in parallel.
  mapfile -t units < <(git ls-files --cached --others --exclude-standard '*.cpp' |
    sort -u | while read -r f; do [ -f "$f" ] && echo "$f"; done)
  echo "lint: clang-tidy on ${#units[@]} translation units, $jobs at a time"
  if ! run-clang-tidy-14 -quiet -p build-tidy -j "$jobs" "${units[@]/#/$PWD/}" > build-tidy/tidy.log 2>&1; then
    sed -i 's/\x1b\[[0-9;]*m//g' build-tidy/tidy.log  # no colours in CI's log
    grep -E -A3 "(warning|error):" build-tidy/tidy.log >&2 || tail -50 build-tidy/tidy.log >&2
    echo "lint: clang-tidy found the above (full log: build-tidy/tidy.log)" >&2
    exit 1
  fi
  echo "lint: clang-tidy clean"
fi
