#!/usr/bin/env bash
# A campaign through a real Slurm: a one-node cluster started on this machine by hand (no
# systemd), the campaign's array job submitted to it, its results brought into one database and
# the campaign analysed; then the array submitted again (it must run nothing) and the daemons
# stopped.
#   bash bench/slurm_campaign.sh [CAMPAIGN.json]        # LIGGGHTS: four cases of 300 grains
#   bash bench/slurm_campaign.sh --dem [CAMPAIGN.json]  # the mini-DEM: two tiny cases sharing
#                                                       # a packing, then `sync` of the tasks
# Needs root (munged and slurmd run as root here) and scripts/setup.sh's slurm group, which it
# installs: bash scripts/setup.sh slurm. Everything it writes is under a fresh folder in /tmp,
# kept for a look (its path is printed); the daemons' logs are there too.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$PWD
siloflux=${SILOFLUX:-$repo/build/bin/siloflux}
[ -x "$siloflux" ] || { echo "slurm_campaign: build siloflux first (bash scripts/build.sh)" >&2; exit 1; }
[ "$(id -u)" -eq 0 ] || { echo "slurm_campaign: run as root (munged, slurmctld and slurmd)" >&2; exit 1; }
bash scripts/setup.sh slurm

engine=liggghts
if [ "${1:-}" = --dem ]; then engine=dem; shift; fi
work=$(mktemp -d /tmp/siloflux-slurm.XXXXXX)
echo "slurm_campaign: working in $work ($engine)"
campaign=${1:-$work/campaign.json}
if [ $# -eq 0 ] && [ $engine = liggghts ]; then
  cat > "$campaign" <<'EOF'
{"name": "slurm-bench",
 "base": {"silo-d": 20, "grains": 300, "discharge-s": 0.6, "no-recycle": true, "fill": "pack"},
 "grains": [{"name": "glass2", "d": 2}], "apertures": [8, 10], "repeats": 2, "seed": 11}
EOF
elif [ $# -eq 0 ]; then
  # Two tiny cases of one grain, one packing between them, 2 s of discharge: seconds each.
  cat > "$campaign" <<'EOF'
{"name": "slurm-dem-bench",
 "base": {"silo-d": 24, "grains": 600, "discharge-s": 2.0, "fill": "pack", "fall-s": 0.5},
 "grains": [{"name": "glass2", "d": 2}], "apertures": [8, 10], "repeats": 1, "seed": 11,
 "packings": "slurm-dem-bench.packings"}
EOF
fi

# --- a one-node Slurm ------------------------------------------------------------------------
host=$(hostname -s)
node=$(slurmd -C | head -1)  # NodeName=... CPUs=... RealMemory=...: this machine as Slurm sees it
mkdir -p "$work/state" "$work/spool" "$work/munge"
cat > "$work/slurm.conf" <<EOF
ClusterName=siloflux-bench
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$work/munge/munge.socket
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
ReturnToService=2
$node
PartitionName=bench Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF=$work/slurm.conf
pids=()
stop_daemons() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  echo "slurm_campaign: daemons stopped (logs in $work)"
}
trap stop_daemons EXIT
munged --force --socket="$work/munge/munge.socket" --pid-file="$work/munge/munged.pid" \
  --log-file="$work/munge/munged.log" --seed-file="$work/munge/munged.seed" --foreground \
  2> "$work/munge/munged.out" &
pids+=($!)
for _ in $(seq 20); do [ -S "$work/munge/munge.socket" ] && break; sleep 0.5; done
slurmctld -D -i > "$work/slurmctld.out" 2>&1 &
pids+=($!)
slurmd -D > "$work/slurmd.out" 2>&1 &
pids+=($!)
for _ in $(seq 60); do
  sinfo -h -o %T 2>/dev/null | grep -q idle && break
  sleep 1
done
sinfo
sinfo -h -o %T | grep -q idle || { echo "slurm_campaign: the node never came up" >&2; tail "$work"/*.log >&2; exit 1; }

# --- the campaign ----------------------------------------------------------------------------
out=$work/campaign
if [ $engine = dem ]; then
  "$siloflux" simulate --campaign "$campaign" --export-slurm "$out" --cpus-per-task 1 \
    --time 0:20:00 --partition bench
  t0=$SECONDS
  (cd / && sbatch --wait "$out"/siloflux-dem.sbatch)
  echo "slurm_campaign: the array ran in $((SECONDS - t0)) s"
  cat "$out"/slurm-*.out
  (cd / && sbatch --wait "$out"/siloflux-sync.sbatch)
  cat "$out"/slurm-sync-*.out
  db=$(ls "$out"/*.db)
  "$siloflux" trials list --db "$db"
  "$siloflux" analyze --db "$db" --campaign --phi-ff 0.56 --accept-curved || true
  # Submitted again, every task finds its case done, and the sync adds nothing.
  rm -f "$out"/slurm-*.out
  (cd "$out" && sbatch --wait siloflux-dem.sbatch)
  grep -h "done before" "$out"/slurm-*.out
  (cd / && sbatch --wait "$out"/siloflux-sync.sbatch)
  grep -h "0 trials inserted" "$out"/slurm-sync-*.out
  echo "slurm_campaign: passed"
  exit 0
fi
"$siloflux" liggghts export --campaign "$campaign" "$out" --ranks 1 --time 0:20:00 \
  --partition bench --fill-s 1.0
t0=$SECONDS
# Submitted from another folder than the campaign's: the job finds it by its --chdir.
(cd / && sbatch --wait "$out"/siloflux-campaign.sbatch)
echo "slurm_campaign: the array ran in $((SECONDS - t0)) s"
cat "$out"/slurm-*.out
"$siloflux" liggghts import "$out" --db "$work/bench.db"
"$siloflux" liggghts import "$out" --db "$work/bench.db"  # again: adds nothing
# 300 grains drain in well under a second: their windows are short and curved, which a
# campaign leaves out by default; the bench is about the path through Slurm, so it takes them.
"$siloflux" analyze --db "$work/bench.db" --campaign --source liggghts --phi-ff 0.56 --accept-curved
# Submitted again, every task finds its case done and runs nothing.
rm -f "$out"/slurm-*.out
(cd "$out" && sbatch --wait siloflux-campaign.sbatch)
grep -h "finished before, skipped" "$out"/slurm-*.out
echo "slurm_campaign: passed"
