// `trials export`: a trial's documents whole, as CSV or JSON, for `import` to restore
// (docs/replay-import.md). The readers of these files are in daq/importers; the import that
// restores them is pipeline/trial_import.
#pragma once

#include <nlohmann/json.hpp>

#include <string>
#include <vector>

#include "db/database.hpp"
#include "db/trials.hpp"

namespace siloflux::pipeline {

// The name of the export's format, in each trial of a JSON export and in each document of a
// CSV export. Version 2 carries the documents whole; version 1 (older exports) had the
// readings, events and metadata only.
inline constexpr const char* export_format = "siloflux trial 2";

enum class ExportFormat { csv, json };

// Everything stored of one trial that the readings do not give, as the JSON `documents` of an
// export: the start (all metadata, seed, scenario, settings, when and by which version), the
// balance, the events with their times, the lines that were not readings, the stop, the
// exclusion, the analysis records.
nlohmann::json trial_documents_json(db::Database& d, std::int64_t trial_id);

// The export of these trials. JSON: one trial object (or an array with `as_array`), the
// dashboard's trial fields, every sample, the documents and the pictures' bytes. CSV: one row
// per sample (host and wall times to the last digit), one per event (for a reader of the file),
// and one document row per trial (its `document` column: the documents and pictures as JSON).
// Refuses a trial that is still being recorded: its stop is not written yet.
std::string export_trials(db::Database& d, const std::vector<db::TrialSummary>& trials,
                          ExportFormat format, bool as_array);

// Writes `text` to `path` through a temporary file renamed into place: never half written.
void write_file_atomically(const std::string& path, const std::string& text);

}  // namespace siloflux::pipeline
