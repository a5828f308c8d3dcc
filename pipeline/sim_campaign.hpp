// Simulated campaigns: grains x apertures x repeats, each case one DEM run recorded through the
// simulated balance like any trial. Cases run in parallel (the DEM is the expensive part; the
// recordings take turns at the database) and a campaign run again after a crash does only the
// cases that have no complete trial yet. The file format is in docs/simulation.md.
#pragma once

#include <nlohmann/json.hpp>

#include <atomic>
#include <functional>
#include <string>
#include <vector>

#include "pipeline/case_state.hpp"
#include "pipeline/simulation.hpp"

namespace siloflux::pipeline {

struct CampaignGrain {
    std::string name;
    double d_mm = 0, d_std_mm = 0, rho = 2500;
    std::vector<double> apertures_mm;  // its own (the grain's "apertures"), else the campaign's
};

struct SimCampaign;
// The apertures a grain is run through: its own, or the campaign's.
const std::vector<double>& apertures_of(const SimCampaign& c, const CampaignGrain& g);

struct SimCampaign {
    std::string name;
    nlohmann::json base = nlohmann::json::object();  // `dem run` keys and "balance", for every case
    std::vector<CampaignGrain> grains;
    std::vector<double> apertures_mm;
    int repeats = 3;
    std::uint64_t seed = 1;
    Transport transport = Transport::memory;
    // "packings": a folder of packings (pipeline/packing.hpp), one per grain and repeat, made
    // there before the first case that needs one and reused by every aperture (as the paper's
    // one packing per grain size); the cases of a grain and repeat then share its seed. None
    // when empty.
    std::string packings;
    // "checkpoint-every-s": how often a running case writes its checkpoint (into the database's
    // folder DB.checkpoints/), from which the next run of the campaign resumes a case cut off.
    double checkpoint_every_s = 300;
    nlohmann::json source;  // the file's JSON as read, kept with exports of the campaign

    // Throws BadInput naming the key or value at fault.
    static SimCampaign parse(const nlohmann::json& j, const std::string& where);
    static SimCampaign read(const std::string& path);
};

struct CampaignCase {
    std::string key;  // "<grain>-D<D>-r<repeat>", unique within the campaign
    const CampaignGrain* grain = nullptr;
    double D_mm = 0;
    int repeat = 0;
    std::uint64_t seed = 0;
    std::string packing;  // the packing file it opens (with "packings"), else empty
};

struct CampaignOutcome {
    CampaignCase c;
    CaseState state = CaseState::failed;  // done_before, recorded or failed
    std::string message;
    nlohmann::json result;  // record_simulated_trial's, or {"trial_id": ...} for done-before
};

struct CampaignRunOptions {
    std::string db;
    int jobs = 0;                        // cases at once; 0 = the cores available
    std::optional<Transport> transport;  // overrides the file's when set
    bool quiet = false;
    std::string command;  // the command line, stored with each trial
    // Set (SIGINT, SIGTERM) to end the campaign: no case starts after it, a recording ends.
    const std::atomic<bool>* interrupt = nullptr;
    InterruptReason interrupt_reason = unexplained_interrupt;
    // Draws the pictures stored with each case's trial (record_simulated_trial); empty: none.
    PictureMaker pictures;
    // Called (one at a time) as each case ends, in the order they end.
    std::function<void(const CampaignOutcome&)> on_case;
    // Called when a packing ("packings") has been made, with its file.
    std::function<void(const std::string&)> on_packing;
    // Only the case of this key (a Slurm array's task); BadInput when the campaign has none.
    std::string only_case;
    // OpenMP threads for each case, over the file's "threads" (a task's --cpus-per-task); 0:
    // the file's, else the cores shared among the jobs.
    int threads = 0;
};

// The campaign's cases in their order (grain, aperture, repeat), each with its seed: the same
// for `simulate --campaign` and `liggghts export --campaign`, so a case is the same run on
// either engine.
std::vector<CampaignCase> campaign_cases(const SimCampaign& campaign);

// A case's `dem run` settings: the campaign's base with the case's grain, aperture and seed.
DemArgs case_dem_args(const SimCampaign& campaign, const CampaignCase& c);

// The catalog entries a case's trial is stored under: the grain's name, sim-D<D>,
// sim-silo-<silo d>.
struct CaseCatalog {
    std::string grain, aperture, silo;
};
CaseCatalog case_catalog(const SimCampaign& campaign, const CampaignCase& c);

// The keys stored with a case's scenario: {"campaign": name, "case": key}.
nlohmann::json case_scenario_keys(const SimCampaign& campaign, const CampaignCase& c);

// The campaign's grains, apertures and silo in the catalog: added when missing (atomically: two
// campaigns started together both find them), checked when there. Throws BadInput.
void ensure_campaign_catalog(db::Database& d, const SimCampaign& campaign);

// The complete trial of a case recorded by `source` (simulation, liggghts) that has its DEM
// record, if any; older complete trials of the case (a run cut off between the two records, or
// recorded again) are excluded from campaigns.
std::optional<std::int64_t> campaign_case_done(db::Database& d, db::TrialSource source,
                                               const std::string& campaign, const std::string& key);

// Validates every case before anything runs, adds the campaign's grains, apertures and silo to
// the catalog (or checks the ones there), and runs the cases not yet done.
std::vector<CampaignOutcome> run_sim_campaign(const SimCampaign& campaign,
                                              const CampaignRunOptions& options);

}  // namespace siloflux::pipeline
