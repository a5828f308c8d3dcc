#!/usr/bin/env bash
# The rooms' boundaries (tests/rooms.txt): every '#include "ROOM/..."' of every C++ file in a
# room must name a room it may use. Prints each crossing with its file and line; exits 1 on any.
# Also checks that docs/architecture.md shows the same table.
set -euo pipefail
root=${1:-$(cd "$(dirname "$0")/.." && pwd)}
table=$root/tests/rooms.txt
declare -A allowed
while IFS= read -r line; do
  case "$line" in ''|'#'*) continue;; esac
  allowed[${line%%:*}]=" ${line#*:} "
done < "$table"
bad=0
for room in "${!allowed[@]}"; do
  [ -d "$root/$room" ] || continue
  while IFS= read -r hit; do
    file=${hit%%:*}; rest=${hit#*:}; lineno=${rest%%:*}
    target=$(sed -E 's/^[^"]*"([a-z_]+)\/.*$/\1/' <<<"$rest")
    header=$(sed -E 's/^[^"]*"([^"]+)".*$/\1/' <<<"$rest")
    if [[ "${allowed[$room]}" != *" $target "* && "${allowed[$room]}" != *" $header "* ]]; then
      echo "${file#$root/}:$lineno: $room/ may not include $target/ (tests/rooms.txt)"
      bad=1
    fi
  done < <(grep -rnE '^\s*#\s*include\s+"[a-z_]+/' "$root/$room" --include='*.cpp' --include='*.hpp' || true)
done
# The document shows the table as it is.
while IFS= read -r line; do
  case "$line" in ''|'#'*) continue;; esac
  if ! grep -qF -- "$line" "$root/docs/architecture.md"; then
    echo "docs/architecture.md does not show the rule '$line' of tests/rooms.txt"
    bad=1
  fi
done < "$table"
[ $bad -eq 0 ] && echo "rooms: every include within its room's rules"
exit $bad
