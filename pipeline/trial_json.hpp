// One trial as JSON, the same for `trials list/show --json` and the dashboard's API.
#pragma once

#include <nlohmann/json.hpp>

#include <optional>

#include "db/trials.hpp"

namespace siloflux::pipeline {

nlohmann::json opt_json(const std::optional<double>& v);  // null when absent

// The summary row, as `trials list --json` prints each trial.
nlohmann::json trial_json(const db::TrialSummary& t);

// The summary with its events, settings, command, version, operator, notes and the list of its
// pictures (names, captions, sizes; `trials show`).
nlohmann::json trial_detail_json(db::Database& db, const db::TrialSummary& t);

}  // namespace siloflux::pipeline
