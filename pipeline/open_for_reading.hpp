// Opening the database for a command or a server that only reads it.
#pragma once

#include <string>

#include "db/database.hpp"

namespace siloflux::pipeline {

// Opened read-only, immutable where its folder may not be written (said once on stderr); a file
// of an older schema is upgraded first where it may be written.
db::Database open_for_reading(const std::string& path);

}  // namespace siloflux::pipeline
