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

#include "pipeline/simulation.hpp"

namespace siloflux::pipeline {

struct CampaignGrain {
    std::string name;
    double d_mm = 0, d_std_mm = 0, rho = 2500;
};

struct SimCampaign {
    std::string name;
    nlohmann::json base = nlohmann::json::object();  // `dem run` keys and "balance", for every case
    std::vector<CampaignGrain> grains;
    std::vector<double> apertures_mm;
    int repeats = 3;
    std::uint64_t seed = 1;
    std::string transport = "memory";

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
};

struct CampaignOutcome {
    CampaignCase c;
    std::string state;  // done-before | recorded | failed
    std::string message;
    nlohmann::json result;  // record_simulated_trial's, or {"trial_id": ...} for done-before
};

struct CampaignRunOptions {
    std::string db;
    int jobs = 0;           // cases at once; 0 = the cores available
    std::string transport;  // overrides the file's when set
    bool quiet = false;
    std::string command;  // the command line, stored with each trial
    // Set (SIGINT, SIGTERM) to end the campaign: no case starts after it, a recording ends.
    const std::atomic<bool>* interrupt = nullptr;
    InterruptReason interrupt_reason = unexplained_interrupt;
    // Called (one at a time) as each case ends, in the order they end.
    std::function<void(const CampaignOutcome&)> on_case;
};

// Validates every case before anything runs, adds the campaign's grains, apertures and silo to
// the catalog (or checks the ones there), and runs the cases not yet done.
std::vector<CampaignOutcome> run_sim_campaign(const SimCampaign& campaign,
                                              const CampaignRunOptions& options);

}  // namespace siloflux::pipeline
