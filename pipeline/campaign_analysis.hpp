// A campaign from the database: every complete, not-excluded trial of a filter analysed again,
// the steady ones grouped and fitted (analysis/campaign), the others counted.
#pragma once

#include <nlohmann/json.hpp>

#include <map>
#include <optional>
#include <string>
#include <vector>

#include "analysis/campaign.hpp"
#include "db/trials.hpp"
#include "pipeline/filter_args.hpp"
#include "pipeline/trial_analysis.hpp"

namespace siloflux::pipeline {

inline constexpr const char* campaign_method = "campaign";
inline constexpr const char* campaign_method_version = "1";

// Which trials a campaign takes, and how they are analysed.
struct CampaignSelect {
    // One window for every trial, or (nullopt) each trial's own (trial_window: the DEM's for a
    // simulated trial, the bench's otherwise).
    std::optional<analysis::WindowConfig> window;
    // Of the copies of one discharge, the newest reparse rather than the original.
    bool prefer_reparse = false;
    // Take trials whose window is curved (flag curved_window) too: by default such a window
    // is not steady and the trial is left out.
    bool accept_curved = false;
};

// Whether a campaign takes a trial's flux, by one rule (docs/analysis.md): a flux was fitted;
// the flow is not no_flow or clogged; no stop lies inside the window; a flow that ended with no
// fill known closed its window before the end; the window is not curved (unless
// accept_curved). Empty: taken; else the reason it is not, for `left_out`.
std::string campaign_refusal(const analysis::FluxResult& flux, bool accept_curved);

// The trials a campaign would take from a filter: complete, not excluded, each discharge once
// (the original, or its newest reparse when asked; an imported copy when the original is not in
// this database), no time-compressed copy, a grain with its density and an aperture, and a
// flux whose class the campaign uses (steady, drained, or ended with the window closed before
// the end). The others are counted by reason.
struct CampaignTrials {
    std::vector<TrialAnalysis> considered;  // every trial analysed, with its flux result
    std::vector<std::size_t> taken;         // indices into `considered`
    std::map<std::string, int> left_out;    // reason -> count
    int taken_ended = 0, taken_flagged = 0;
};
CampaignTrials take_campaign_trials(db::Database& db, const db::TrialFilter& filter,
                                    const CampaignSelect& select);

struct CampaignRun {
    analysis::CampaignResult result;
    analysis::CampaignConfig config;
    CampaignSelect select;
    std::vector<TrialAnalysis> trials;    // every trial considered, with its flux result
    std::map<std::string, int> left_out;  // reason -> count
    // Taken: trials whose flow ended with no fill known (their window closed before the end),
    // and trials whose interval carries a flag (few degrees of freedom, rho at its limit).
    int taken_ended = 0, taken_flagged = 0;
    nlohmann::json json(ParamNames names = ParamNames::cli) const;  // messages name `names`
};

CampaignRun analyse_campaign_from_db(db::Database& db, const db::TrialFilter& filter,
                                     const CampaignSelect& select,
                                     const analysis::CampaignConfig& config);

// The plan's grain x aperture pairs (and every other pair with trials) with the trials the
// campaign would take of each, and how many are still needed; pairs not in the plan need
// `default_repeats`.
struct CoverageRow {
    std::string grain, aperture;
    double d_mm = 0, D_mm = 0;
    int repeats = 0, good = 0, missing = 0;
    bool planned = true;
};
struct Coverage {
    std::vector<CoverageRow> rows;
    std::map<std::string, int> left_out;  // what the campaign would leave out, and why
};
Coverage campaign_coverage(db::Database& db, const CampaignSelect& select, int default_repeats);

std::int64_t store_campaign(db::Database& db, const CampaignRun& run, const nlohmann::json& filter);

// The campaign's message for the person who asked, naming the parameter as they give it: a
// campaign that cannot estimate phi_ff says how to give it (--phi-ff on the command line,
// phi_ff in a query).
std::string campaign_message(const analysis::CampaignResult& r, ParamNames names);

// What to run next on a campaign just recorded into `db_path` (its lines, for the person who ran
// it): `analyze --campaign` as it stands, with --accept-curved when only that takes its trials,
// with --phi-ff when it cannot estimate phi_ff itself, or why it fails.
std::string campaign_analysis_hint(db::Database& db, const std::string& db_path);

}  // namespace siloflux::pipeline
