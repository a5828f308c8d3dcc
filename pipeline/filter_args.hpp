// The trial filters shared by `trials list`, `analyze --campaign`, `report` and the server's API,
// and the analysis window given as text ("0.5,2"): checked here, whoever parsed them.
#pragma once

#include <nlohmann/json.hpp>

#include <optional>
#include <string>

#include "db/trials.hpp"

#include "analysis/flux_fit.hpp"

namespace siloflux::pipeline {

// How the values were given, so that a message names them as the caller did: on the command line
// ("--D-min must be > 0") or as a query's parameters ("D_min must be > 0").
enum class ParamNames { cli, query };

// A filter's or window's value by its query name ("D_min", "window_kg"), as `names` spells it
// ("--D-min", "--window-kg" on the command line).
std::string param_name(const std::string& query_name, ParamNames names);

struct FilterArgs {
    std::optional<std::string> grain, since, until, status, source;
    std::optional<double> d, D, D_min, D_max, ratio_min, ratio_max;
    bool excluded = false;

    // Checks the values (BadInput naming the bad one as `names` spells it) and builds the filter.
    db::TrialFilter filter(ParamNames names = ParamNames::cli) const;
    nlohmann::json json() const;  // as stored with campaign analyses
};

// Parses "a,b" into two numbers; throws BadInput naming `what`.
std::pair<double, double> parse_pair(const std::string& text, const std::string& what);

// The window given as a mass window ("from,to" kg discharged) and/or a time window ("delay,length"
// s), missing halves from the bench's default; nullopt when neither is given. Throws BadInput
// naming a bad value as `names` spells it (`--window-kg`, or `window_kg` in a query).
std::optional<analysis::WindowConfig> window_from(const std::optional<std::string>& window_kg,
                                                  const std::optional<std::string>& time_window,
                                                  ParamNames names = ParamNames::cli);

}  // namespace siloflux::pipeline
