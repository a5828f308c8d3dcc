#include "pipeline/liggghts_campaign.hpp"

#include <fmt/format.h>
#include <unistd.h>

#include <cctype>
#include <deque>
#include <filesystem>
#include <fstream>
#include <regex>
#include <vector>

#include "db/database.hpp"
#include "pipeline/errors.hpp"
#include "pipeline/json_file.hpp"

namespace siloflux::pipeline {

namespace fs = std::filesystem;

namespace {

constexpr const char* manifest_format = "siloflux liggghts campaign";
constexpr int manifest_version = 1;

// case-lib.sh: how a case starts, resumes from a restart file, and ends; sourced by run-local.sh
// and the Slurm job, in the case's folder.
constexpr const char* case_lib_script =
    R"sh(# How a case of campaign {name} starts, resumes and ends: sourced by run-local.sh and the
# Slurm job in the case's folder. Written by `siloflux liggghts export --campaign`.
# A case cut off before its end (a time limit, a kill, a power cut) resumes from its newest
# restart file whose step its M(t) got past (the run went on from that file: it was written
# whole); the rows of {mass} to that step are kept, and the resumed run's rows put after them.
# A case cut off in its fill (no restart file yet) starts again.

# The resumed run's M(t) ({mass_resume}) after the rows of {mass} to the restart's step.
case_merge() {{
  [ -f {mass_resume} ] && [ -f {resume_step} ] || return 0
  local s
  s=$(cat {resume_step})
  {{ awk -v s="$s" '/^#/ || $1 + 0 <= s + 0' {mass}
     awk -v s="$s" '!/^#/ && $1 + 0 > s + 0' {mass_resume}; }} > {mass}.tmp
  mv {mass}.tmp {mass}
  rm -f {mass_resume} {resume_step}
}}

# The restart files' steps, newest first.
case_restart_steps() {{
  ls {restart_dir} 2>/dev/null | sed -n 's/^silo\.\([0-9][0-9]*\)\.restart$/\1/p' | sort -n -r
}}

# Sets the array `deck` (LIGGGHTS' arguments) and `case_note` (what it does): the resume from
# the newest whole restart file, or the run from the start.
case_start() {{
  case_merge
  rm -f {failed}
  local last=0 step found=""
  [ -s {mass} ] && last=$(awk '!/^#/ && NF >= 2 {{ s = $1 }} END {{ print s + 0 }}' {mass})
  for step in $(case_restart_steps); do
    if [ "$step" -lt "$last" ]; then found=$step; break; fi
  done
  if [ -n "$found" ]; then
    echo "$found" > {resume_step}
    deck=(-in {resume_deck} -var restart_file {restart_dir}/silo.$found.restart)
    case_note="resumes from {restart_dir}/silo.$found.restart (step $found of {mass}'s $last)"
    echo "---- resumed from {restart_dir}/silo.$found.restart" >> {log}
  else
    rm -f {mass} {mass_resume} {resume_step} {log} {dumps}/dump.*.txt {restart_dir}/silo.*.restart
    deck=(-in in.silo)
    case_note="starts"
  fi
}}

# Keeps the two newest restart files (LIGGGHTS writes one a hundredth of the discharge; the older
# of the two is whole even while the newer is being written), every 30 s while process $1 runs.
# (Its sleeps are of a second: it ends within one of the run, and holds nothing open after it.)
case_prune() {{
  local k
  while kill -0 "$1" 2>/dev/null; do
    for step in $(case_restart_steps | tail -n +3); do rm -f {restart_dir}/silo.$step.restart; done
    for k in $(seq 30); do kill -0 "$1" 2>/dev/null || return 0; sleep 1; done
  done
}}

# After LIGGGHTS ended with status $1: M(t) put together, then {done}, or {failed} with the
# reason (also in `case_why`).
case_end() {{
  case_merge
  if [ "$1" -eq 0 ] && [ -s {mass} ]; then
    touch {done}
    rm -f {restart_dir}/silo.*.restart  # (a finished case needs none)
    return 0
  fi
  if [ "$1" -ne 0 ]; then
    case_why="LIGGGHTS failed (exit status $1)"
  else
    case_why="LIGGGHTS ended (exit status 0) but wrote no M(t) into {mass}"
  fi
  echo "$case_why; see {log}" > {failed}
  return 1
}}
)sh";

// run-local.sh: the cases without a done marker, N at a time. Bash for `wait -n`.
constexpr const char* run_local_script = R"sh(#!/usr/bin/env bash
# Runs the cases of campaign {name} that have not finished yet, N at a time, on this machine.
# Written by `siloflux liggghts export --campaign`; docs/simulation.md describes the folder.
#   ./run-local.sh            one case at a time, each on one core
#   ./run-local.sh -j 4       four cases at a time
#   ./run-local.sh -n 2       each case on 2 MPI ranks (mpirun)
# A case that ran to its end leaves cases/<case>/done; one that failed, cases/<case>/failed; its
# output is cases/<case>/log.txt. Run again, it skips the finished cases and resumes one that
# was cut off from its newest restart file (case-lib.sh). Then:
#   siloflux liggghts import <this folder> --db FILE
# LIGGGHTS=/path/to/liggghts picks another build than the one on the PATH.
set -euo pipefail
cd "$(dirname "$0")"
jobs=1
ranks=1
usage() {{ echo "usage: $0 [-j CASES_AT_ONCE] [-n MPI_RANKS_PER_CASE]" >&2; exit 2; }}
while getopts "j:n:h" opt; do
  case $opt in
    j) jobs=$OPTARG ;;
    n) ranks=$OPTARG ;;
    *) usage ;;
  esac
done
shift $((OPTIND - 1))
[ $# -eq 0 ] || usage
for v in "$jobs" "$ranks"; do
  case $v in ''|*[!0-9]*|0*) echo "$0: -j and -n take a whole number >= 1, not '$v'" >&2; exit 2 ;; esac
done
liggghts=${{LIGGGHTS:-liggghts}}
command -v "$liggghts" >/dev/null 2>&1 ||
  {{ echo "$0: '$liggghts' is not on the PATH (Debian: apt-get install liggghts)" >&2; exit 1; }}
# Open MPI refuses root without these, and more ranks than cores without --oversubscribe.
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1

root=$(pwd)
run_case() {{
  local dir=$1 rc=0
  (
    cd "$dir"
    # shellcheck source=/dev/null
    . "$root/{case_lib}"
    case_start
    echo "run-local: $dir $case_note"
    if [ "$ranks" -gt 1 ]; then
      mpirun --oversubscribe -np "$ranks" "$liggghts" "${{deck[@]}}" >> {log} 2>&1 &
    else
      "$liggghts" "${{deck[@]}}" >> {log} 2>&1 &
    fi
    run=$!
    case_prune "$run" > /dev/null 2>&1 &
    prune=$!
    wait "$run" || rc=$?
    kill "$prune" 2>/dev/null || true
    if case_end "$rc"; then
      echo "run-local: $dir done"
    else
      echo "run-local: $dir FAILED: $case_why; see $dir/{log}" >&2
    fi
  )
}}

started=0
skipped=0
while read -r dir; do
  [ -n "$dir" ] || continue
  if [ -f "$dir/{done}" ]; then skipped=$((skipped + 1)); continue; fi
  while [ "$(jobs -rp | wc -l)" -ge "$jobs" ]; do wait -n || true; done
  run_case "$dir" &
  started=$((started + 1))
done < {cases}
wait
failed=0
while read -r dir; do
  [ -z "$dir" ] || [ ! -f "$dir/{failed}" ] || failed=$((failed + 1))
done < {cases}
echo "run-local: $started cases run, $skipped finished before, $failed failed"
[ "$failed" -eq 0 ]
)sh";

// The Slurm array job: one task per line of cases.txt, the settings at the top.
constexpr const char* sbatch_script = R"sh(#!/bin/bash
# Slurm array job for campaign {name}: one task per case, each on {ranks} MPI rank(s).
# Edit the #SBATCH lines for your cluster (an unused one starts with ##), then, from any folder:
#   sbatch {dir}/{sbatch}
# or ./submit.sh, which also submits the import to run once every task has ended well.
# Each task runs `mpirun -np <ranks> liggghts -in in.silo` in its case's folder (cases.txt, line
# = task number) and leaves cases/<case>/done when the run ends well, cases/<case>/failed (with
# the reason) when it does not, the time limit included; submitted again, the array skips the
# finished cases and resumes those cut off from their newest restart file (case-lib.sh): a case
# longer than the time limit finishes over several submissions. Then:
#   siloflux liggghts import {dir} --db FILE
#SBATCH --job-name=siloflux-{job}
#SBATCH --array=1-{count}
#SBATCH --ntasks={ranks}
#SBATCH --cpus-per-task=1
# Memory: LIGGGHTS' peak per rank for the largest case ({grains} grains over {ranks} rank(s)),
# twice what was measured ({mem_note}).
#SBATCH --mem-per-cpu={mem_mb}M
#SBATCH --time={time}
# Slurm warns the batch shell {grace_s} s before the limit, so that a case cut off says so.
#SBATCH --signal=B:USR1@{grace_s}
#SBATCH --chdir={dir}
{partition}
{account}
#SBATCH --output=slurm-%A_%a.out

set -euo pipefail
# ---- your cluster's modules: load LIGGGHTS and MPI here, e.g.
# module load openmpi liggghts
# ----
campaign={dir}
cd "$campaign" 2>/dev/null || {{
  echo "$campaign: the campaign's folder is not there (moved after export? export it again where it is)" >&2
  exit 1
}}
task=${{SLURM_ARRAY_TASK_ID:?submit this with sbatch: it is an array job}}
dir=$(sed -n "${{task}}p" {cases})
[ -n "$dir" ] || {{ echo "task $task: no such line in {cases}" >&2; exit 1; }}
if [ -f "$dir/{done}" ]; then echo "$dir: finished before, skipped"; exit 0; fi
# Open MPI refuses root without these.
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
liggghts=${{LIGGGHTS:-liggghts}}
ranks=${{SLURM_NTASKS:-{ranks}}}
cd "$dir"
# shellcheck source=/dev/null
. "$campaign/{case_lib}"
case_start
echo "task $task: $dir on $ranks rank(s) on $(hostname): $case_note"
# mpirun in the background, so that the shell takes Slurm's warning while the run goes on.
rc=0
mpirun -np "$ranks" "$liggghts" "${{deck[@]}}" >> {log} 2>&1 &
run=$!
case_prune "$run" > /dev/null 2>&1 &
prune=$!
cut_off() {{
  kill -TERM "$run" 2>/dev/null || true
  wait "$run" 2>/dev/null || true
  kill "$prune" 2>/dev/null || true
  case_merge
  echo "stopped by Slurm's time limit ({time}) before the run ended; its M(t) to then is in {mass}: submit again, and it resumes from its newest restart file (a case cut off in its fill starts again)" > {failed}
  echo "task $task: $dir CUT OFF by the time limit ({time}): submit again to resume it" >&2
  exit 1
}}
trap cut_off USR1
wait "$run" || rc=$?
trap - USR1
kill "$prune" 2>/dev/null || true
if case_end "$rc"; then
  echo "task $task: $dir done"
else
  echo "task $task: $dir FAILED: $case_why; see $dir/{log}" >&2
  exit 1
fi
)sh";

// The import, as a job of its own: submit.sh runs it once every task has ended well.
constexpr const char* import_script = R"sh(#!/bin/bash
# Imports campaign {name} into a database once its array job has ended (submit.sh chains it with
# --dependency=afterok: it runs only when every task ended well). siloflux must be on the PATH
# of the compute node (load its module below, or give SILOFLUX=/path/to/siloflux).
#SBATCH --job-name=siloflux-{job}-import
#SBATCH --ntasks=1
#SBATCH --time=1:00:00
#SBATCH --chdir={dir}
{partition}
{account}
#SBATCH --output=slurm-import-%j.out

set -euo pipefail
# ---- your cluster's modules, if siloflux is one
# ----
cd {dir}
# The database: SILOFLUX_DB (sbatch passes the environment), else campaign.db here.
db=${{SILOFLUX_DB:-{dir}/campaign.db}}
"${{SILOFLUX:-siloflux}}" liggghts import {dir} --db "$db"
)sh";

// Submits the array job, then (unless --no-import) the import after it.
constexpr const char* submit_script = R"sh(#!/bin/bash
# Submits campaign {name}'s array job to Slurm, then the import job, which Slurm starts only once
# every task has ended well (--dependency=afterok). ./submit.sh --no-import submits the array only.
set -euo pipefail
cd {dir}
case "${{1:-}}" in ''|--no-import) ;; *) echo "usage: $0 [--no-import]" >&2; exit 2 ;; esac
array=$(sbatch --parsable {sbatch})
array=${{array%%;*}}
echo "submitted the array job $array ({count} tasks)"
if [ "${{1:-}}" != --no-import ]; then
  import=$(sbatch --parsable --dependency=afterok:"$array" {import})
  echo "submitted the import job ${{import%%;*}}: it runs once every task of $array has ended well"
fi
)sh";

// sbatch's forms: minutes, M:S, H:M:S, D-H, D-H:M, D-H:M:S, each field after the first (and the
// hours after a day) below its next unit: 25:99 (99 seconds) is refused, as sbatch would.
long check_slurm_time(const std::string& t) {
    static const std::regex form(R"(^(?:(\d+)-)?(\d+)(?::(\d{1,2}))?(?::(\d{1,2}))?$)");
    std::smatch m;
    auto refuse = [&](const std::string& why) {
        return BadInput(fmt::format(
            "--time must be a Slurm time limit (MINUTES, H:MM:SS or D-HH:MM:SS), not '{}'{}", t,
            why.empty() ? "" : ": " + why));
    };
    if (!std::regex_match(t, m, form)) throw refuse("");
    // The fields after an optional D-: without a day, 1 = minutes, 2 = M:S, 3 = H:M:S; after a
    // day, H, H:M, H:M:S.
    std::vector<long> f;
    for (int i = 2; i <= 4; ++i)
        if (m[i].matched) f.push_back(std::stol(m[i].str()));
    const bool days = m[1].matched;
    const long d = days ? std::stol(m[1].str()) : 0;
    long h = 0, min = 0, sec = 0;
    if (days)
        h = f[0], min = f.size() > 1 ? f[1] : 0, sec = f.size() > 2 ? f[2] : 0;
    else if (f.size() == 1)
        min = f[0];
    else if (f.size() == 2)
        min = f[0], sec = f[1];
    else
        h = f[0], min = f[1], sec = f[2];
    // Each field below its next unit; the leading one may be any size (90 minutes, 30 hours).
    const bool leading_minutes = !days && f.size() <= 2;
    if (days && h >= 24) throw refuse(fmt::format("{} hours after the day", h));
    if (!leading_minutes && min >= 60) throw refuse(fmt::format("{} minutes", min));
    if (sec >= 60) throw refuse(fmt::format("{} seconds", sec));
    const long total = ((d * 24 + h) * 60 + min) * 60 + sec;
    if (total == 0)  // (0 is no limit to Slurm; the job needs one to be warned before it)
        throw refuse("no time at all: give the limit, which the job is warned before");
    return total;
}

// Seconds before the time limit at which Slurm warns the task (--signal): five minutes, or a
// tenth of a short limit (at least 30 s, which LIGGGHTS needs to stop).
long warning_s(const std::string& time) {
    return std::clamp(check_slurm_time(time) / 10, 30L, 300L);
}

// LIGGGHTS' peak memory per MPI rank, in MB, for `grains` over `ranks`: measured on this
// project's decks with Debian's LIGGGHTS 3.8 (docs/simulation.md), twice that for the
// neighbour lists' growth and the MPI buffers of a real cluster.
constexpr double liggghts_base_mb = 47, liggghts_kb_per_grain = 1.5;
long memory_mb_per_rank(int grains, int ranks) {
    const double per_rank = static_cast<double>(grains) / ranks;
    return static_cast<long>(
        std::ceil(2.0 * (liggghts_base_mb + liggghts_kb_per_grain * per_rank / 1024.0)));
}

// The export's folder as the job scripts name it (#SBATCH --chdir and the shell): an absolute
// path without blanks or quotes, which an #SBATCH line cannot hold.
std::string plain_absolute(const std::string& dir) {
    auto abs = fs::absolute(dir).lexically_normal().string();
    static const std::regex plain(R"(^[A-Za-z0-9_./+:@=,\-]+$)");
    if (!std::regex_match(abs, plain))
        throw BadInput(fmt::format(
            "the campaign's folder {} has a blank or a quote in its path, which the Slurm job's "
            "#SBATCH --chdir line cannot hold: export it into a folder whose path has none",
            abs));
    return abs;
}

void check_slurm(const SlurmSettings& s, const std::string& dir) {
    plain_absolute(dir);
    if (s.ranks < 1 || s.ranks > 100000)
        throw BadInput(
            fmt::format("--ranks must be 1 to 100000 MPI ranks per case, not {}", s.ranks));
    check_slurm_time(s.time);
    static const std::regex name_re(R"(^[A-Za-z0-9_.\-]*$)");
    if (!std::regex_match(s.partition, name_re))
        throw BadInput(
            fmt::format("--partition must be a Slurm partition's name, not '{}'", s.partition));
    if (!std::regex_match(s.account, name_re))
        throw BadInput(
            fmt::format("--account must be a Slurm account's name, not '{}'", s.account));
}

// A folder's name for the job name: letters, digits and - _ . only.
std::string job_name(const std::string& s) {
    std::string out;
    for (char ch : s)
        out += std::isalnum(static_cast<unsigned char>(ch)) || ch == '-' || ch == '_' || ch == '.'
                   ? ch
                   : '_';
    return out;
}

std::string case_folder(const CampaignCase& k) { return "cases/" + job_name(k.key); }

std::string script_text(const char* pattern, const SimCampaign& c, const CampaignExportOptions& o,
                        std::size_t count, int most_grains) {
    const auto dir = plain_absolute(o.dir);
    return fmt::format(
        fmt::runtime(pattern), fmt::arg("name", c.name), fmt::arg("job", job_name(c.name)),
        fmt::arg("dir", dir), fmt::arg("grains", most_grains),
        fmt::arg("mem_mb", memory_mb_per_rank(most_grains, o.slurm.ranks)),
        fmt::arg("mem_note",
                 fmt::format("{:g} MB + {:g} KB a grain", liggghts_base_mb, liggghts_kb_per_grain)),
        fmt::arg("grace_s", warning_s(o.slurm.time)), fmt::arg("import", import_sbatch_name),
        fmt::arg("count", count), fmt::arg("ranks", o.slurm.ranks), fmt::arg("time", o.slurm.time),
        fmt::arg("partition", o.slurm.partition.empty()
                                  ? "##SBATCH --partition=PARTITION"
                                  : "#SBATCH --partition=" + o.slurm.partition),
        fmt::arg("account", o.slurm.account.empty() ? "##SBATCH --account=ACCOUNT"
                                                    : "#SBATCH --account=" + o.slurm.account),
        fmt::arg("sbatch", sbatch_name), fmt::arg("cases", campaign_cases_list),
        fmt::arg("done", case_done_marker), fmt::arg("failed", case_failed_marker),
        fmt::arg("log", case_log_name), fmt::arg("mass", sim::liggghts::mass_name),
        fmt::arg("dumps", sim::liggghts::dump_dir), fmt::arg("case_lib", case_lib_name),
        fmt::arg("mass_resume", sim::liggghts::mass_resume_name),
        fmt::arg("resume_step", case_resume_step_name),
        fmt::arg("resume_deck", sim::liggghts::resume_deck_name),
        fmt::arg("restart_dir", sim::liggghts::restart_dir));
}

// The last `n` lines of a file, or "" when there is none.
std::string tail_of(const fs::path& p, std::size_t n) {
    std::ifstream f(p);
    std::deque<std::string> lines;
    for (std::string l; std::getline(f, l);) {
        lines.push_back(l);
        if (lines.size() > n) lines.pop_front();
    }
    std::string out;
    for (const auto& l : lines) out += l + "\n";
    return out;
}

void write_file(const fs::path& p, const std::string& text, bool executable) {
    std::ofstream f(p);
    f << text;
    f.close();
    if (!f) throw std::runtime_error(fmt::format("cannot write {}", p.string()));
    if (executable)
        fs::permissions(p, fs::perms::owner_exec | fs::perms::group_exec | fs::perms::others_exec,
                        fs::perm_options::add);
}

// Writes a campaign's folder whole: `fill` writes into a sibling folder (made with the
// subfolder `sub`), which is then moved into place, so there is never a half-written export.
// Refuses a target that exists and is not empty unless `force`.
template <class Fill>
void write_folder_whole(const std::string& dir, bool force, const char* sub, Fill fill) {
    std::error_code ec;
    const fs::path target(dir);
    if (fs::exists(target, ec) && !fs::is_empty(target, ec) && !force)
        throw BadInput(fmt::format("{} exists and is not empty (--force to write into it)", dir));
    fs::path tmp = target;
    tmp += fmt::format(".siloflux-tmp-{}", ::getpid());
    fs::remove_all(tmp, ec);
    fs::create_directories(tmp / sub, ec);
    if (ec)
        throw std::runtime_error(fmt::format("cannot create {}: {}", tmp.string(), ec.message()));
    try {
        fill(tmp);
        move_into_place(tmp, target);
    } catch (...) {
        fs::remove_all(tmp, ec);
        throw;
    }
}

}  // namespace

bool is_campaign_folder(const std::string& dir) {
    std::error_code ec;
    return fs::is_regular_file(fs::path(dir) / campaign_manifest_name, ec);
}

std::vector<ExportedCase> export_liggghts_campaign(const SimCampaign& c,
                                                   const CampaignExportOptions& o) {
    check_slurm(o.slurm, o.dir);
    // Every case's deck made (and so checked) before anything is written.
    std::vector<ExportedCase> out;
    std::vector<sim::liggghts::Deck> decks;
    nlohmann::json cases = nlohmann::json::array();
    for (const auto& k : campaign_cases(c)) {
        try {
            decks.push_back(make_liggghts_deck(case_dem_args(c, k), o.fill_s));
        } catch (const BadInput& e) {
            throw BadInput(fmt::format("{}: case {}: {}", c.name, k.key, e.what()));
        }
        ExportedCase e{k, case_folder(k), decks.back().manifest["grains"].get<int>()};
        cases.push_back({{"case", k.key},
                         {"folder", e.folder},
                         {"grain", k.grain->name},
                         {"d_mm", k.grain->d_mm},
                         {"D_mm", k.D_mm},
                         {"repeat", k.repeat},
                         {"seed", k.seed},
                         {"grains", e.grains}});
        out.push_back(std::move(e));
    }
    for (std::size_t i = 0; i < out.size(); ++i)
        for (std::size_t j = 0; j < i; ++j)
            if (out[i].folder == out[j].folder)
                throw BadInput(fmt::format("{}: cases {} and {} would share the folder {}", c.name,
                                           out[j].c.key, out[i].c.key, out[i].folder));

    write_folder_whole(o.dir, o.force, "cases", [&](const fs::path& tmp) {
        std::string list;
        for (std::size_t i = 0; i < out.size(); ++i) {
            write_deck(decks[i], (tmp / out[i].folder).string(), false);
            list += out[i].folder + "\n";
        }
        nlohmann::json manifest = {{"format", manifest_format},
                                   {"version", manifest_version},
                                   {"name", c.name},
                                   {"campaign", c.source},
                                   {"fill_s", o.fill_s},
                                   {"slurm",
                                    {{"ranks", o.slurm.ranks},
                                     {"time", o.slurm.time},
                                     {"partition", o.slurm.partition},
                                     {"account", o.slurm.account}}},
                                   {"cases", cases}};
        write_file(tmp / campaign_manifest_name, manifest.dump(2) + "\n", false);
        write_file(tmp / campaign_cases_list, list, false);
        int most = 0;
        for (const auto& e : out) most = std::max(most, e.grains);
        auto script = [&](const char* pattern) {
            return script_text(pattern, c, o, out.size(), most);
        };
        write_file(tmp / case_lib_name, script(case_lib_script), false);
        write_file(tmp / run_local_name, script(run_local_script), true);
        write_file(tmp / sbatch_name, script(sbatch_script), true);
        write_file(tmp / import_sbatch_name, script(import_script), true);
        write_file(tmp / submit_name, script(submit_script), true);
    });
    return out;
}

namespace {

// The mini-DEM's array job: one task per line of cases.txt (a case key).
constexpr const char* dem_sbatch_script = R"sh(#!/bin/bash
# Slurm array job for the mini-DEM campaign {name}: one task per case ({count} cases), each on
# {cpus} core(s) (OpenMP threads = --cpus-per-task). Edit the #SBATCH lines for your cluster (an
# unused one starts with ##), then ./submit.sh (the array, then the sync after it), or
#   sbatch {dir}/{sbatch}
# Task i runs line i + 1 of cases.txt:
#   siloflux simulate --campaign campaign.json --case KEY --db tasks/KEY.db
# A task cut off (the time limit, a preemption) leaves its checkpoint in tasks/KEY.db.checkpoints/:
# submitted again, the array skips the cases done and resumes the others from their checkpoints.
# Then every task's trial goes into one database:
#   siloflux sync {dir}/tasks/*.db --into {db}
#SBATCH --job-name=siloflux-{job}
#SBATCH --array=0-{last}
#SBATCH --ntasks=1
#SBATCH --cpus-per-task={cpus}
#SBATCH --time={time}
#SBATCH --chdir={dir}
{partition}
{account}
#SBATCH --output=slurm-%A_%a.out

set -euo pipefail
# ---- your cluster's modules, if siloflux needs any
# ----
cd {dir} 2>/dev/null || {{
  echo "{dir}: the campaign's folder is not there (moved after export? export it again where it is)" >&2
  exit 1
}}
task=${{SLURM_ARRAY_TASK_ID:?submit this with sbatch: it is an array job}}
key=$(sed -n "$((task + 1))p" {cases})
[ -n "$key" ] || {{ echo "task $task: no line $((task + 1)) in {cases}" >&2; exit 1; }}
threads=${{SLURM_CPUS_PER_TASK:-{cpus}}}
export OMP_NUM_THREADS=$threads
echo "task $task: case $key on $threads core(s) of $(hostname)"
exec "${{SILOFLUX:-{siloflux}}}" simulate --campaign {campaign} --case "$key" --db "{tasks}/$key.db" --jobs 1 --threads "$threads"
)sh";

// The sync of the tasks' databases into one, as a job of its own after the array.
constexpr const char* dem_sync_script = R"sh(#!/bin/bash
# Merges the trials of campaign {name}'s tasks (tasks/*.db) into {db}; submit.sh runs it once
# the array has ended (--dependency=afterany: the tasks that finished are merged even when one
# did not; run it again after resubmitting those). Running it again adds nothing.
#SBATCH --job-name=siloflux-{job}-sync
#SBATCH --ntasks=1
#SBATCH --time=1:00:00
#SBATCH --chdir={dir}
{partition}
{account}
#SBATCH --output=slurm-sync-%j.out

set -euo pipefail
cd {dir}
shopt -s nullglob
dbs=({tasks}/*.db)
[ ${{#dbs[@]}} -gt 0 ] || {{ echo "no task database in {dir}/{tasks}: did the array run?" >&2; exit 1; }}
"${{SILOFLUX:-{siloflux}}}" sync "${{dbs[@]}}" --into {db}
)sh";

constexpr const char* dem_submit_script = R"sh(#!/bin/bash
# Submits campaign {name}'s array job to Slurm, then the sync job, which Slurm starts once every
# task has ended (--dependency=afterany). ./submit.sh --no-sync submits the array only.
set -euo pipefail
cd {dir}
case "${{1:-}}" in ''|--no-sync) ;; *) echo "usage: $0 [--no-sync]" >&2; exit 2 ;; esac
array=$(sbatch --parsable {sbatch})
array=${{array%%;*}}
echo "submitted the array job $array ({count} tasks)"
if [ "${{1:-}}" != --no-sync ]; then
  sync=$(sbatch --parsable --dependency=afterany:"$array" {sync})
  echo "submitted the sync job ${{sync%%;*}}: it merges the tasks into {db} once $array has ended"
fi
)sh";

}  // namespace

std::vector<CampaignCase> export_dem_slurm_campaign(const SimCampaign& c,
                                                    const DemSlurmExportOptions& o) {
    SlurmSettings slurm{1, o.time, o.partition, o.account};
    check_slurm(slurm, o.dir);
    if (o.cpus_per_task < 1 || o.cpus_per_task > 4096)
        throw BadInput(fmt::format("--cpus-per-task must be 1 to 4096 cores per case, not {}",
                                   o.cpus_per_task));
    const auto dir = plain_absolute(o.dir);
    const auto siloflux = plain_absolute(o.siloflux);
    const auto db = plain_absolute(o.db.empty() ? dir + "/" + job_name(c.name) + ".db" : o.db);
    auto cases = campaign_cases(c);
    // Each case checked before anything is written; a key is a file's name in tasks/.
    for (const auto& k : cases) {
        try {
            case_dem_args(c, k).config();
        } catch (const BadInput& e) {
            throw BadInput(fmt::format("{}: case {}: {}", c.name, k.key, e.what()));
        }
        if (job_name(k.key) != k.key)
            throw BadInput(fmt::format(
                "{}: case {}: its key is not a plain file name (letters, digits, - _ .), which "
                "its task's database takes: rename the grain",
                c.name, k.key));
    }
    write_folder_whole(o.dir, o.force, dem_tasks_dir, [&](const fs::path& tmp) {
        std::string list;
        for (const auto& k : cases) list += k.key + "\n";
        write_file(tmp / campaign_cases_list, list, false);
        write_file(tmp / dem_campaign_name, c.source.dump(2) + "\n", false);
        auto script = [&](const char* pattern) {
            return fmt::format(
                fmt::runtime(pattern), fmt::arg("name", c.name), fmt::arg("job", job_name(c.name)),
                fmt::arg("dir", dir), fmt::arg("count", cases.size()),
                fmt::arg("last", cases.size() - 1), fmt::arg("cpus", o.cpus_per_task),
                fmt::arg("time", o.time), fmt::arg("siloflux", siloflux), fmt::arg("db", db),
                fmt::arg("partition", o.partition.empty() ? "##SBATCH --partition=PARTITION"
                                                          : "#SBATCH --partition=" + o.partition),
                fmt::arg("account", o.account.empty() ? "##SBATCH --account=ACCOUNT"
                                                      : "#SBATCH --account=" + o.account),
                fmt::arg("sbatch", dem_sbatch_name), fmt::arg("sync", dem_sync_sbatch_name),
                fmt::arg("cases", campaign_cases_list), fmt::arg("campaign", dem_campaign_name),
                fmt::arg("tasks", dem_tasks_dir));
        };
        write_file(tmp / dem_sbatch_name, script(dem_sbatch_script), true);
        write_file(tmp / dem_sync_sbatch_name, script(dem_sync_script), true);
        write_file(tmp / submit_name, script(dem_submit_script), true);
    });
    return cases;
}

CampaignImport import_liggghts_campaign(const CampaignImportOptions& o) {
    const fs::path dir(o.dir);
    const auto manifest_path = (dir / campaign_manifest_name).string();
    auto m = read_json_file(manifest_path, "campaign manifest (is this a campaign export?)");
    if (!m.is_object() || m.value("format", "") != manifest_format)
        throw BadInput(fmt::format("{}: not a siloflux campaign export (\"format\" is not \"{}\")",
                                   manifest_path, manifest_format));
    if (!m.contains("version") || m["version"] != manifest_version)
        throw BadInput(fmt::format("{}: version {} is not this siloflux's ({})", manifest_path,
                                   m.value("version", nlohmann::json()).dump(), manifest_version));
    if (!m.contains("campaign") || !m.contains("cases") || !m["cases"].is_array())
        throw BadInput(fmt::format("{}: no \"campaign\" or \"cases\"", manifest_path));
    CampaignImport out;
    out.campaign = SimCampaign::parse(m["campaign"], manifest_path + ": campaign");
    const auto& c = out.campaign;
    const auto cases = campaign_cases(c);
    // The manifest's list is what the scripts ran: it must be the campaign's, case for case.
    if (m["cases"].size() != cases.size())
        throw BadInput(fmt::format("{}: {} cases listed, the campaign has {}", manifest_path,
                                   m["cases"].size(), cases.size()));
    for (std::size_t i = 0; i < cases.size(); ++i) {
        const auto& e = m["cases"][i];
        if (!e.is_object() || e.value("case", "") != cases[i].key ||
            e.value("folder", "") != case_folder(cases[i]))
            throw BadInput(fmt::format("{}: case {} is listed as {}, the campaign's is {} in {}",
                                       manifest_path, i + 1, e.dump(), cases[i].key,
                                       case_folder(cases[i])));
    }
    {
        db::Database d(o.db, db::OpenMode::create);
        ensure_campaign_catalog(d, c);
    }
    for (const auto& k : cases) {
        CaseImportOutcome oc{k, CaseState::failed, "", "", std::nullopt, std::nullopt};
        const fs::path folder = dir / case_folder(k);
        {
            db::Database d(o.db, db::OpenMode::existing);
            oc.trial_id = campaign_case_done(d, db::TrialSource::liggghts, c.name, k.key);
        }
        std::error_code ec;
        if (oc.trial_id) {
            oc.state = CaseState::done_before;
            oc.message = fmt::format("trial {}", *oc.trial_id);
        } else if (fs::exists(folder / case_failed_marker, ec)) {
            oc.state = CaseState::failed;
            oc.message = fmt::format("the run failed ({})",
                                     tail_of(folder / case_failed_marker, 1).substr(0, 200));
            if (!oc.message.empty() && oc.message.back() == '\n') oc.message.pop_back();
            oc.log_tail = tail_of(folder / case_log_name, 8);
        } else if (!fs::exists(folder / case_done_marker, ec)) {
            oc.state = CaseState::unfinished;
            oc.message = fs::exists(folder / case_log_name, ec)
                             ? "running, or stopped before its end"
                             : "not started";
            oc.log_tail = tail_of(folder / case_log_name, 8);
        } else {
            try {
                auto names = case_catalog(c, k);
                LiggghtsImport li{folder.string(),          o.db,       names.grain,
                                  names.aperture,           names.silo, o.command,
                                  case_scenario_keys(c, k), o.pictures};
                // The folder must hold this case's deck, not another's copied over it.
                auto own = read_json_file((folder / sim::liggghts::manifest_name).string(),
                                          "case's export manifest");
                auto want = case_dem_args(c, k).to_json();
                if (!own.contains("scenario") || !own["scenario"].is_object() ||
                    own["scenario"].value("seed", nlohmann::json()) != want["seed"] ||
                    own["scenario"].value("D", nlohmann::json()) != want["D"] ||
                    own["scenario"].value("d", nlohmann::json()) != want["d"])
                    throw BadInput(fmt::format("{}: not case {}'s deck (its seed, D or d differ)",
                                               (folder / sim::liggghts::manifest_name).string(),
                                               k.key));
                oc.run = import_liggghts_run(li);
                oc.trial_id = oc.run->trial_id;
                oc.state = CaseState::imported;
                oc.message = fmt::format("trial {}", oc.run->trial_id);
            } catch (const BadInput& e) {
                oc.state = CaseState::failed;
                oc.message = fmt::format("cannot import: {}", e.what());
            } catch (const sim::liggghts::BadFile& e) {
                oc.state = CaseState::failed;
                oc.message = fmt::format("cannot import: {}", e.what());
            }
        }
        if (o.on_case) o.on_case(oc);
        out.cases.push_back(std::move(oc));
    }
    return out;
}

}  // namespace siloflux::pipeline
