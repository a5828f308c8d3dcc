// The readers of `import`: siloflux's raw captures, CSV files of time and mass (another logger's,
// a spreadsheet's, siloflux's own export) and siloflux's JSON export. Each turns a file into
// balance lines for the same parser and recorder as the bench, with what the file says of the
// trial. They throw BadFile with the file and line at fault, and never echo raw bytes; the
// fuzzers (tests/fuzz/) drive them with arbitrary files.
#pragma once

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/errors.hpp"

namespace siloflux::daq {

// A file that cannot be imported: the message names the file and the line at fault.
class BadFile : public InputError {
  public:
    using InputError::InputError;
};

// A line to record: its time since the start of recording, and the bytes.
struct ImportLine {
    double t_s;
    std::string bytes;
};

// The longest time a record may carry, in s from the start of its file (about 31 years). Longer
// times are refused with the line: they are not a trial, and they would overflow the driver's
// nanosecond clock (a signed 64-bit count holds about 292 years).
inline constexpr double max_record_time_s = 1e9;

struct ImportEvent {
    std::optional<double> t_s;
    std::string kind, note;
};

// One trial as a file gives it.
struct ImportedTrial {
    std::string
        format;  // "raw capture", "CSV import", "siloflux CSV export", "siloflux JSON export"
    std::vector<ImportLine> lines;
    std::uint64_t invalid = 0;  // framer overflows (captures): bad lines too
    std::vector<ImportEvent> events;
    // The trial the file records: a siloflux export's trial, or the one a capture names.
    std::string uid;
    // A siloflux JSON export's metadata (catalog entries by name, the fill, who and what).
    std::string grain, aperture, silo, operator_name, notes, settings_json;
    std::optional<double> fill_kg;
    // The exported trial's own copy fields, when it was itself a copy.
    std::string copy_of_uid;
    std::optional<double> time_scale;
    // A siloflux JSON export's pictures (a simulated trial's slices), their bytes decoded.
    struct Picture {
        std::string name, caption;
        std::optional<double> t_s;
        std::string bytes;
        std::string created_utc{};
    };
    std::vector<Picture> pictures;
    // A siloflux export of format 2 ("siloflux trial 2") carries the trial's documents whole:
    // `documents_json` (the start, events, raw lines, stop, exclusion and analysis records, as
    // pipeline/trial_export writes them; empty for an older export or another logger's file)
    // and every sample as stored, its wall time too (`stored`, in order). The import restores
    // them as they were.
    std::string documents_json;
    struct StoredSample {
        std::int64_t seq = 0;
        double t_s = 0, wall_unix_s = 0, value = 0;
        std::string unit;
        bool stable = true;
        std::string raw;  // escaped, as stored
    };
    std::vector<StoredSample> stored;
};

struct CsvOptions {
    std::string time_col, mass_col, unit;  // empty: found from the header
    // s, ms, min or h. Empty: the time column's header ("time (ms)", "t_min"), else seconds,
    // or epoch milliseconds found by their size (10^11 to 10^14).
    std::string time_unit;
};

// A raw capture (docs/replay-import.md): the received bytes after "recording_started", through
// the driver's framer; the trial it names ("E t trial UID"), if it does. Refused when it holds
// no reading.
ImportedTrial read_capture(const std::string& path);

// A CSV of time and mass. siloflux's own export (columns trial_uid, seq, t_s, raw, event, ...)
// gives one trial per trial_uid, with its events and its times exactly as recorded; any other
// CSV gives one trial, its times counted from the first row. Equal times are data (a balance
// that paused); a time that goes back is refused.
std::vector<ImportedTrial> read_csv(const std::string& path, const CsvOptions& o);

// siloflux's JSON export (`trials export --format json`): one trial, or an array of them.
std::vector<ImportedTrial> read_json_export(const std::string& path);

// `auto`: a capture by its first line, JSON by its first character, else CSV.
std::string detect_format(const std::string& path);

}  // namespace siloflux::daq
