// A campaign beyond one machine: the cases of a `simulate --campaign` file exported as LIGGGHTS
// decks, one folder a case, with a script that runs them here and a Slurm array job that runs
// them on a cluster; then the finished cases imported as trials of the campaign. The folder's
// layout is in docs/simulation.md.
#pragma once

#include <nlohmann/json.hpp>

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/liggghts.hpp"
#include "pipeline/sim_campaign.hpp"

namespace siloflux::pipeline {

inline constexpr const char* campaign_manifest_name = "siloflux-campaign.json";
inline constexpr const char* campaign_cases_list = "cases.txt";  // line i: array task i's folder
inline constexpr const char* run_local_name = "run-local.sh";
inline constexpr const char* sbatch_name = "siloflux-campaign.sbatch";
inline constexpr const char* import_sbatch_name = "siloflux-import.sbatch";  // after the array
inline constexpr const char* submit_name = "submit.sh";      // the array, then the import (afterok)
inline constexpr const char* case_done_marker = "done";      // left by a case that ran to its end
inline constexpr const char* case_failed_marker = "failed";  // left by a case whose run failed
inline constexpr const char* case_log_name = "log.txt";      // LIGGGHTS' output
inline constexpr const char* case_lib_name = "case-lib.sh";  // a case's start, resume and end
inline constexpr const char* case_resume_step_name = "resume-step.txt";  // while resumed

// The Slurm settings written at the top of the array job.
struct SlurmSettings {
    int ranks = 1;                   // MPI ranks per case (--ntasks)
    std::string time = "4:00:00";    // each task's limit, as sbatch reads it
    std::string partition, account;  // left commented out when empty
};

struct CampaignExportOptions {
    std::string dir;
    double fill_s = 1.5;
    SlurmSettings slurm;
    bool force = false;
};

struct ExportedCase {
    CampaignCase c;
    std::string folder;  // relative to the campaign's folder
    int grains = 0;
};

// Writes every case's deck, the manifest, cases.txt, run-local.sh and the Slurm job into
// options.dir (through a sibling folder moved into place). Every case is checked first; throws
// BadInput naming the case and the value.
std::vector<ExportedCase> export_liggghts_campaign(const SimCampaign& campaign,
                                                   const CampaignExportOptions& options);

// True when `dir` holds a campaign export (its manifest), not a single deck.
bool is_campaign_folder(const std::string& dir);

struct CaseImportOutcome {
    CampaignCase c;
    CaseState state = CaseState::failed;  // imported, done_before, unfinished or failed
    std::string message;
    std::string log_tail;  // the last lines of the case's log, for unfinished and failed cases
    std::optional<std::int64_t> trial_id;
    std::optional<ImportedRun> run;  // for imported cases
};

struct CampaignImportOptions {
    std::string dir, db;
    std::string command;    // the command line, stored with each trial
    PictureMaker pictures;  // each case's pictures (import_liggghts_run); empty: none
    // Called as each case is dealt with, in the campaign's order.
    std::function<void(const CaseImportOutcome&)> on_case;
};

struct CampaignImport {
    SimCampaign campaign;
    std::vector<CaseImportOutcome> cases;
};

// The mini-DEM's campaign as a Slurm array (`simulate --campaign C --export-slurm DIR`): one
// task per case, each `simulate --campaign campaign.json --case KEY` into a database of its own
// (tasks/KEY.db, its checkpoints beside it, so that a task cut off by the time limit resumes
// when submitted again), OpenMP threads from --cpus-per-task; then `siloflux sync` brings the
// tasks' trials into one database (submit.sh chains it after the array). Packings are made by
// the first task of a grain that needs one and reused by the others (a lock on the file).
inline constexpr const char* dem_sbatch_name = "siloflux-dem.sbatch";
inline constexpr const char* dem_sync_sbatch_name = "siloflux-sync.sbatch";
inline constexpr const char* dem_campaign_name = "campaign.json";
inline constexpr const char* dem_tasks_dir = "tasks";

struct DemSlurmExportOptions {
    std::string dir;
    int cpus_per_task = 1;
    std::string time = "24:00:00", partition, account;
    std::string siloflux;  // the binary the tasks run (default: the one exporting)
    std::string db;        // the database sync merges into (default: DIR/<campaign>.db)
    bool force = false;
};

// Writes campaign.json (the campaign as read, its packings folder inside DIR), cases.txt, the
// array job, the sync job and submit.sh into options.dir, through a sibling folder moved into
// place. Every case is checked first; throws BadInput naming the case or the setting.
std::vector<CampaignCase> export_dem_slurm_campaign(const SimCampaign& campaign,
                                                    const DemSlurmExportOptions& options);

// Imports every finished case of the campaign folder not yet in the database, with the
// campaign's catalog entries and its campaign and case keys, as `simulate --campaign` stores
// its trials; a second import adds nothing. Throws BadInput for a folder that is not a
// campaign export or whose manifest does not match its campaign.
CampaignImport import_liggghts_campaign(const CampaignImportOptions& options);

}  // namespace siloflux::pipeline
