#!/usr/bin/env bash
# Coverage of Q's 95 % interval on a loaded host: TRIALS simulated-balance trials (default 100),
# each a sim-scale on a pseudo-terminal recorded by `acquire` (the real driver, the real
# time stamps), PARALLEL at a time (default 2), while a two-thread DEM run loads the machine.
# Each trial is analysed twice from the same rows: on the balance's clock (the default) and on
# the host's stamps (--host-times). Prints one line per trial and, for both, the share of
# intervals that hold the known Q (sim-scale's --flux-g-s), with its binomial standard error.
#   bash bench/clock_coverage.sh [TRIALS] [PARALLEL] [KEEP_DIR]   (after scripts/build.sh)
#   bash bench/clock_coverage.sh --analyse KEEP_DIR                 (the kept trials again)
# KEEP_DIR keeps the recordings (one database per trial, its Q in its name), so that a changed
# analysis is measured on the same trials. The goal (issue 31): at least 93 % on the balance's
# clock.
set -euo pipefail
cd "$(dirname "$0")/.."
src=build/bin/siloflux
[ -x "$src" ] || { echo "clock_coverage: build first (bash scripts/build.sh)" >&2; exit 2; }
command -v jq >/dev/null || { echo "clock_coverage: needs jq (scripts/setup.sh)" >&2; exit 2; }
work=$(mktemp -d /tmp/siloflux-coverage-XXXXXX)
bin=$work/siloflux
cp "$src" "$bin"  # a rebuild during the run does not change the program under test
load=
trap '[ -n "$load" ] && kill $load 2>/dev/null; pkill -f "$work/siloflux" 2>/dev/null; rm -rf "$work"' EXIT

analyse() {  # one database (trial 1, Q in g/s in its name): a row of both analyses
  local db=$1 q b h
  q=$(basename "$db" .db); q=${q##*-q}
  b=$("$bin" analyze --db "$db" --trial 1 --no-store --json 2>/dev/null || true)
  h=$("$bin" analyze --db "$db" --trial 1 --no-store --json --host-times 2>/dev/null || true)
  jq -rn --argjson b "${b:-null}" --argjson h "${h:-null}" --arg n "$(basename "$db" .db)" --arg q "$q" '
    def row(a): if a == null or a.Q_kg_s == null then "- - -" else
      "\(a.Q_kg_s) \(a.Q_ci95_kg_s) \(if ((a.Q_kg_s - ($q|tonumber)/1000) | fabs) <= a.Q_ci95_kg_s then 1 else 0 end)" end;
    "\($n) \($q) \(row($b)) \(row($h)) \($b.times.jitter_rms_s // "-") \($b.times.jitter_max_s // "-")"'
}
summary() {
  awk -v secs="$1" '
    { print }
    $5 != "-" { n1++; c1 += $5 } $8 != "-" { n2++; c2 += $8 }
    END {
      p1 = n1 ? c1 / n1 : 0; p2 = n2 ? c2 / n2 : 0
      printf "balance clock: %d of %d intervals hold the known Q: %.1f %% (± %.1f)\n", c1, n1, 100 * p1, 100 * sqrt(p1 * (1 - p1) / (n1 ? n1 : 1))
      printf "host stamps:   %d of %d intervals hold the known Q: %.1f %% (± %.1f)\n", c2, n2, 100 * p2, 100 * sqrt(p2 * (1 - p2) / (n2 ? n2 : 1))
      if (secs != "") printf "recorded in %d s, beside a two-thread DEM run\n", secs
    }'
}
echo "trial Q_g_s  Q_clock ci95_clock in_clock  Q_host ci95_host in_host  jitter_rms_s jitter_max_s"
if [ "${1:-}" = "--analyse" ]; then
  [ -d "${2:-}" ] || { echo "clock_coverage: --analyse needs the folder of kept trials" >&2; exit 2; }
  for db in "$2"/trial*.db; do analyse "$db"; done | summary ""
  exit 0
fi
trials=${1:-100}
parallel=${2:-2}
keep=${3:-$work/trials}
for v in "$trials" "$parallel"; do
  case "$v" in ''|*[!0-9]*|0) echo "clock_coverage: TRIALS and PARALLEL are whole numbers > 0, not '$v'" >&2; exit 2;; esac
done
mkdir -p "$keep"
"$bin" dem run --grains 20000 --d 2 --D 12 --silo-d 60 --threads 2 --discharge-s 3600 \
  --quiet > /dev/null 2>&1 &
load=$!
one() {  # trial I: a flux of 100-300 g/s, seed I
  local i=$1 q=$(( 100 + 50 * ($1 % 5) )) link=$work/bal$1
  local db=$keep/trial$(printf %03d "$i")-q$q.db
  "$bin" sim-scale --flux-g-s "$q" --seed "$i" --fill-g 3000 --symlink "$link" --duration 40 \
    > /dev/null 2> "$work/scale$i.log" &
  local scale=$!
  for _ in $(seq 100); do [ -e "$link" ] && break; sleep 0.05; done
  "$bin" acquire --port "$link" --db "$db" --duration 26 --quiet > /dev/null 2> "$work/acq$i.log" || true
  kill "$scale" 2>/dev/null || true
  wait "$scale" 2>/dev/null || true
}
started=$(date +%s)
workers=()
for i in $(seq "$trials"); do
  kill -0 "$load" 2>/dev/null || { echo "clock_coverage: the DEM load ended early" >&2; exit 1; }
  one "$i" &
  workers+=($!)
  while [ "$(for w in "${workers[@]}"; do kill -0 "$w" 2>/dev/null && echo; done | wc -l)" -ge "$parallel" ]; do
    sleep 0.2
  done
done
wait "${workers[@]}"
secs=$(( $(date +%s) - started ))
kill "$load" 2>/dev/null || true
for db in "$keep"/trial*.db; do analyse "$db"; done | summary "$secs"
