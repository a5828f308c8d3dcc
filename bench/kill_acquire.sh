#!/usr/bin/env bash
# Durability under SIGKILL: kills `acquire` at random moments, ROUNDS times (default 20), and
# checks after each kill that the database is intact, that every sample older than the commit
# interval (1 s, plus a sample period and 0.3 s of slack) is on disk, and that the next writer
# marks the trial interrupted. Prints one line per round and a summary; exits 1 on any failure.
#   bash bench/kill_acquire.sh [ROUNDS]     (after scripts/build.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-20}
case "$rounds" in ''|*[!0-9]*) echo "kill_acquire: ROUNDS must be a whole number, not '$rounds'" >&2; exit 2;; esac
bin=build/bin/siloflux
[ -x "$bin" ] || { echo "kill_acquire: build first (bash scripts/build.sh)" >&2; exit 2; }
command -v sqlite3 >/dev/null || { echo "kill_acquire: needs the sqlite3 shell (scripts/setup.sh)" >&2; exit 2; }
dir=$(mktemp -d /tmp/siloflux-kill-XXXXXX)
db=$dir/kill.db
"$bin" sim-scale --flux-g-s 100 > "$dir/port" 2> "$dir/scale.log" &
scale=$!
trap 'kill $scale 2>/dev/null || true; rm -rf "$dir"' EXIT
for _ in $(seq 50); do [ -s "$dir/port" ] && break; sleep 0.1; done
port=$(head -1 "$dir/port")
failures=0
for round in $(seq "$rounds"); do
  "$bin" acquire --port "$port" --db "$db" --quiet > /dev/null 2>&1 &
  acq=$!
  # Wait for this round's first committed sample, then kill at a random moment 0.2-5 s later.
  for _ in $(seq 200); do
    n=$(sqlite3 "$db" "SELECT count(*) FROM samples WHERE trial_id = $round" 2>/dev/null || echo 0)
    [ "${n:-0}" -gt 0 ] && break
    sleep 0.1
  done
  sleep "$(awk -v s=$RANDOM 'BEGIN { srand(s); printf "%.2f", 0.2 + 4.8 * rand() }')"
  kill_at=$(date +%s.%N)
  kill -9 $acq
  wait $acq 2>/dev/null || true
  ok=$(sqlite3 "$db" "PRAGMA integrity_check")
  last=$(sqlite3 "$db" "SELECT max(wall_unix_s) FROM samples WHERE trial_id = $round")
  age=$(awk -v k="$kill_at" -v l="${last:-0}" 'BEGIN { printf "%.2f", k - l }')
  verdict=ok
  if [ "$ok" != ok ] || awk -v a="$age" 'BEGIN { exit !(a > 1.4) }'; then verdict=FAIL; failures=$((failures + 1)); fi
  echo "round $round: integrity $ok, newest sample on disk $age s before the kill: $verdict"
done
# Readers report every one of them interrupted (no stop record, no live recorder).
interrupted=$("$bin" trials list --db "$db" --status interrupted --json | grep -c '"status": "interrupted"' || true)
echo "trials reported interrupted: $interrupted of $rounds"
[ "$interrupted" -eq "$rounds" ] || failures=$((failures + 1))
echo "kill_acquire: $rounds kills, $failures failures"
[ "$failures" -eq 0 ]
