// The command that records a trial like a stored one again: `trials repeat`.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "db/database.hpp"

namespace siloflux::pipeline {

struct RepeatCommand {
    std::vector<std::string> argv;  // "siloflux", the command and its flags
    // A bench trial not recorded from a port (an import, a replay): argv holds "PORT" for the
    // operator to replace.
    bool needs_port = false;
    std::int64_t trial_id = 0;  // the trial repeated
    std::string source;         // its source, for the message about PORT
};

// A bench trial (or a copy of one): the `acquire` with its port, line settings, duration,
// catalog entries, fill, drop height, tare and operator, and --repeat-of (so also a trial that
// `acquire` recorded from sim-scale). A DEM trial of `simulate`: the `simulate` with its stored
// scenario as flags (the DEM's and the balance model's, the seed too), so that on the memory
// transport it records the same M(t) again. `db_path` is the database the command records into.
RepeatCommand repeat_command(const db::Database& d, const std::string& db_path,
                             const std::string& id_or_uid);

}  // namespace siloflux::pipeline
