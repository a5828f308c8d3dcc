// A campaign from the database: every complete, not-excluded trial of a filter analysed again,
// the steady ones grouped and fitted (analysis/campaign), the others counted.
#pragma once

#include <nlohmann/json.hpp>

#include <map>
#include <string>
#include <vector>

#include "analysis/campaign.hpp"
#include "apps/trial_analysis.hpp"
#include "db/trials.hpp"

namespace siloflux::app {

inline constexpr const char* campaign_method = "campaign";
inline constexpr const char* campaign_method_version = "1";

struct CampaignRun {
    analysis::CampaignResult result;
    analysis::CampaignConfig config;
    analysis::WindowConfig window;
    std::vector<TrialAnalysis> trials;    // every trial considered, with its flux result
    std::map<std::string, int> left_out;  // reason -> count
    // Taken: trials whose flow ended with no fill known (their window closed before the end),
    // and trials whose interval carries a flag (few degrees of freedom, rho at its limit).
    int taken_ended = 0, taken_flagged = 0;
    nlohmann::json json() const;
};

CampaignRun analyse_campaign_from_db(db::Database& db, const db::TrialFilter& filter,
                                     const analysis::WindowConfig& window,
                                     const analysis::CampaignConfig& config);

std::int64_t store_campaign(db::Database& db, const CampaignRun& run, const nlohmann::json& filter);

}  // namespace siloflux::app
