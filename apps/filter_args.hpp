// The trial filters shared by `trials list`, `analyze --campaign` and `report`.
#pragma once

#include <nlohmann/json.hpp>

#include <optional>
#include <string>

#include "db/trials.hpp"

// CLI11 is included only where options are declared: its header costs every file that includes
// it about 15 s of compilation (its validators are built in each one).
namespace CLI {
class App;
}  // namespace CLI

namespace siloflux::app {

struct FilterArgs {
    std::optional<std::string> grain, since, until, status, source;
    std::optional<double> d, D, D_min, D_max, ratio_min, ratio_max;
    bool excluded = false;

    void add(CLI::App* cmd, bool with_status_and_excluded = true);
    // Checks the values (UsageError naming the bad one) and builds the filter.
    db::TrialFilter filter() const;
    nlohmann::json json() const;  // as stored with campaign analyses
};

}  // namespace siloflux::app
