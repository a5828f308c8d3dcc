// `import`, `reparse` and `replay`: a file's trials, a capture parsed again, a recorded trial
// played again, each through the same recorder and database as the bench. A siloflux export of
// format 2 comes back whole: its start, samples with their wall times, events, raw lines, stop,
// exclusion, analysis records and pictures as they were, the trial marked as a copy.
#pragma once

#include <atomic>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "daq/importers.hpp"
#include "db/trials.hpp"
#include "pipeline/acquisition.hpp"

namespace siloflux::pipeline {

struct ImportOptions {
    std::string file, db_path;
    std::string format = "auto";  // auto, capture, csv or json
    daq::CsvOptions csv;
    // Given on the command line: they take the place of what the file says.
    std::string grain, aperture, silo, operator_name, notes;
    std::optional<double> fill_kg;
    bool reparse = false;    // a raw capture parsed again into a copy of its trial
    std::string reparse_of;  // ... of this trial (default: the one the capture names)
    bool again = false;      // bytes imported before: stored again, as a copy of the first
    std::string command;     // the command line, stored with each trial
};

struct ImportResult {
    std::int64_t trial_id = 0;
    std::string uid, format, copy_of_uid;
    db::TrialStatus status = db::TrialStatus::complete;
    db::TrialSource source = db::TrialSource::import;
    std::int64_t samples = 0, bad_lines = 0;
    int events = 0;
    std::size_t pictures = 0, analyses = 0;
    bool whole = false;  // a format-2 export: every document restored as it was
};

// Reads and checks the whole file before the database is touched, then writes each of its
// trials; on any failure every trial written is removed again (never half done). Throws
// daq::BadFile for a file that cannot be read, BadInput for a bad option, a capture of another
// trial, a trial exported while being recorded, or bytes imported before (unless `again`).
std::vector<ImportResult> import_file(const ImportOptions& options);

struct ReplayOptions {
    std::string db_path, trial;
    double speed = 1.0;
    bool max = false;  // as fast as possible (in-process only)
    std::string command;
};

struct ReplayResult {
    std::int64_t trial_id = 0, replay_of = 0, samples = 0, bad_lines = 0;
    std::string uid;
    bool complete = false;  // false: interrupted, the trial ended aborted
};

// A copy of the trial from its lines, in this process, at `speed` (or as fast as possible): the
// original's start document (its notes too), on the original's clock.
ReplayResult replay_in_process(const ReplayOptions& options, const std::atomic<bool>& interrupt,
                               const InterruptReason& why = unexplained_interrupt);
// The recording played by a simulated balance on a pseudo-terminal, once a client starts
// continuous print (CP), for a second siloflux or any serial tool; `symlink` names the device
// too. After the last line the device stays open and silent until `interrupt` (Ctrl-C), as a
// balance left on does: the recorder ends its trial itself (q, --duration). The database is only
// read.
void replay_to_pty(const ReplayOptions& options, const std::string& symlink,
                   const std::atomic<bool>& interrupt);

}  // namespace siloflux::pipeline
