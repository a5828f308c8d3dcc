#!/usr/bin/env bash
# The mini-DEM's throughput per grain against the size of the silo (issue: 10^4, 10^5 and
# 2*10^5 grains): d = 2 mm, packed, D = 14 mm, one thread, 0.3 s of discharge, the column of the
# same height in each (the silo's diameter grows as the square root of the grains: 60 mm for
# 10^4). The first size is the baseline, run in the same invocation; each size's runs are
# interleaved with the others' (--repeats), and the ratio is of medians.
#   bash bench/dem_scale.sh [--repeats N] [--discharge-s S] [--fall-s S] [GRAINS ...]
# Prints, per size: the silo, the neighbour builds, the throughput (particle-steps/s, the run's
# own steps), its ratio to the baseline (goal: >= 0.85), the contacts per grain at the end, the
# peak memory (goal: <= 1.0 KB a grain) and the build's share of the wall time.
# The packings are made once (dem fill --save) into SILOFLUX_SCALE_DIR (default
# /tmp/siloflux-dem-scale) and reused: making them is not what is measured.
set -euo pipefail
cd "$(dirname "$0")/.."
siloflux=${SILOFLUX:-$PWD/build/bin/siloflux}
[ -x "$siloflux" ] || { echo "dem_scale: build siloflux first (bash scripts/build.sh)" >&2; exit 1; }
repeats=1 discharge=0.3 fall=1.5
sizes=()
while [ $# -gt 0 ]; do
  case "$1" in
    --repeats) repeats=$2; shift 2 ;;
    --discharge-s) discharge=$2; shift 2 ;;
    --fall-s) fall=$2; shift 2 ;;
    -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
    -*) echo "dem_scale: unknown option $1" >&2; exit 2 ;;
    *) sizes+=("$1"); shift ;;
  esac
done
[ ${#sizes[@]} -gt 0 ] || sizes=(10000 100000 200000)
for n in "${sizes[@]}" "$repeats"; do
  [[ $n =~ ^[1-9][0-9]*$ ]] || { echo "dem_scale: grains and --repeats are whole numbers, not '$n'" >&2; exit 2; }
done
work=${SILOFLUX_SCALE_DIR:-/tmp/siloflux-dem-scale}
mkdir -p "$work"
silo_of() { awk -v n="$1" 'BEGIN { printf "%.1f", 60 * sqrt(n / 10000) }'; }
flags() { echo --d 2 --silo-d "$(silo_of "$1")" --grains "$1" --fill pack --fall-s "$fall" --threads 1; }
for n in "${sizes[@]}"; do
  pack=$work/pack-$n-fall$fall.pack
  if [ ! -f "$pack" ]; then
    t0=$SECONDS
    # shellcheck disable=SC2046
    "$siloflux" dem fill $(flags "$n") --save "$pack" --quiet > /dev/null
    echo "dem_scale: made the packing of $n grains in $((SECONDS - t0)) s ($pack)"
  fi
done
for r in $(seq "$repeats"); do
  for n in "${sizes[@]}"; do
    pack=$work/pack-$n-fall$fall.pack
    # (0.3 s is too short for a window of Q: the run exits 1 for that, which is not what is
    # measured here, and its JSON says so; a run that fails otherwise leaves no JSON, and the
    # table names it and its error file.)
    rm -f "$work/run-$n-$r.json"
    # shellcheck disable=SC2046
    /usr/bin/time -f %M -o "$work/rss-$n-$r" "$siloflux" dem run $(flags "$n") --D 14 --packing "$pack" \
      --discharge-s "$discharge" --no-recycle --quiet --json > "$work/run-$n-$r.json" \
      2> "$work/run-$n-$r.err" || true
  done
done
python=/usr/bin/python3
"$python" - "$work" "$repeats" "${sizes[@]}" <<'EOF'
import json, statistics, sys
work, repeats, sizes = sys.argv[1], int(sys.argv[2]), [int(s) for s in sys.argv[3:]]
rows = []
for n in sizes:
    runs = []
    for r in range(1, repeats + 1):
        try:
            runs.append(json.load(open(f"{work}/run-{n}-{r}.json")))
        except (OSError, ValueError):
            sys.exit(f"dem_scale: the run of {n} grains (repeat {r}) gave no result: "
                     f"see {work}/run-{n}-{r}.err")
    rss = [int(open(f"{work}/rss-{n}-{r}").read().split()[-1]) for r in range(1, repeats + 1)]
    tp = statistics.median(j["throughput_particle_steps_per_s"] for j in runs)
    rows.append((n, runs[0]["params"].get("silo_d_mm"), tp, statistics.median(rss), runs, rss))
base = rows[0][2]
print(f"{'grains':>8} {'silo mm':>8} {'M steps/s':>10} {'ratio':>6} {'KB/grain':>9} "
      f"{'builds':>7} {'build %':>8} {'contacts/grain':>15}")
# (contacts a grain: twice the touching pairs at the end over the grains still in the silo)
for n, silo, tp, rss, runs, all_rss in rows:
    j = runs[0]
    build = j.get("neighbour_build_s")
    share = f"{100 * build / j['wall_s']:.1f}" if build is not None else "-"
    contacts = f"{2 * j['touching_pairs_at_end'] / (n - j['grains_out']):.2f}"
    print(f"{n:>8} {silo if silo else '-':>8} {tp / 1e6:>10.2f} {tp / base:>6.2f} "
          f"{rss / n:>9.2f} {j.get('neighbour_builds', '-'):>7} {share:>8} {contacts:>15}")
print(f"ratio: the throughput against the first size's ({sizes[0]} grains), median of "
      f"{repeats} run{'s' if repeats > 1 else ''}; goal >= 0.85. KB/grain: peak RSS of the run "
      f"over the grains; goal <= 1.0.")
no_q = sum(j.get("Q_kg_s") is None for row in rows for j in row[4])
if no_q:
    print(f"({no_q} of the runs exited 1, as a discharge this short has no steady window for Q: "
          "not what is measured here, their throughput counts the same)")
EOF
