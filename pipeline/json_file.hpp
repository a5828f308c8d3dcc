// A JSON file a user gave (a scenario, a campaign, an export's manifest), read whole.
#pragma once

#include <nlohmann/json.hpp>

#include <string>

namespace siloflux::pipeline {

// Throws BadInput naming the file: one that cannot be read ("cannot read the WHAT PATH"), or is
// not JSON (with the parser's line and column), or gives one key twice in an object.
nlohmann::json read_json_file(const std::string& path, const char* what);

}  // namespace siloflux::pipeline
