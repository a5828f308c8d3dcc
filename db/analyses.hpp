// Analysis records: each run of an analysis adds one (a trial's flux, the DEM's own results for
// a simulated trial, a campaign), naming its method and version with its parameters and
// results as JSON. Records are never overwritten. The one place they are written and read.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "db/database.hpp"

namespace siloflux::db {

enum class AnalysisScope { trial, campaign };

struct AnalysisRecord {
    std::int64_t id = 0;
    AnalysisScope scope = AnalysisScope::trial;
    std::optional<std::int64_t> trial_id;  // scope trial
    std::string method, version, params_json, results_json, created_utc;
};

// Appends a record (its id is set here, and created_utc when it is empty: a copy of a trial
// keeps its records' times); returns its id.
std::int64_t store_analysis_record(Database& db, const AnalysisRecord& record);
// The record of that id and scope, if there is one.
std::optional<AnalysisRecord> load_analysis_record(const Database& db, std::int64_t id,
                                                   AnalysisScope scope);
// Every record of one trial, oldest first.
std::vector<AnalysisRecord> trial_analysis_records(const Database& db, std::int64_t trial_id);

}  // namespace siloflux::db
