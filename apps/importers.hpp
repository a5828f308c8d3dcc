// The readers of `import`: siloflux's raw captures and CSV files of time and mass. Both turn a
// file into balance lines for the same parser and recorder as the bench. Throw UsageError with
// the file and line at fault; the fuzzers (tests/fuzz/) drive them with arbitrary bytes.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace siloflux::app {

// A line to record: its time since the start of recording, and the bytes.
struct ImportLine {
    double t_s;
    std::string bytes;
};

// The longest time a record may carry, in s from the start of its file (about 31 years). Longer
// times are refused with the line: they are not a trial, and they would overflow the driver's
// nanosecond clock (a signed 64-bit count holds about 292 years).
inline constexpr double max_record_time_s = 1e9;

struct CsvOptions {
    std::string time_col, mass_col, unit;  // empty: found from the header
};

// A raw capture (docs/replay-import.md): the received bytes after "recording_started", through
// the driver's framer. `invalid` receives the count of invalid frames.
std::vector<ImportLine> read_capture(const std::string& path, std::uint64_t& invalid);

// A CSV of time and mass (a spreadsheet, another logger, siloflux's own export).
std::vector<ImportLine> read_csv(const std::string& path, const CsvOptions& o);

}  // namespace siloflux::app
