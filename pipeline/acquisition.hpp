// The bench acquisition pipeline: serial port -> OHAUS driver -> trial in SQLite, with the live
// line and the operator's keys. `acquire` and `demo` both run it.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "daq/ohaus_balance.hpp"
#include "daq/serial_port.hpp"
#include "daq/simulated_balance.hpp"
#include "db/trials.hpp"

namespace siloflux::pipeline {

// Why a run was interrupted, for its trial's stop record: the CLI says which signal came; a
// caller that does not know says "interrupted".
using InterruptReason = std::function<std::string()>;
inline std::string unexplained_interrupt() { return "interrupted"; }

struct AcquireOptions {
    daq::SerialSettings serial;
    daq::BalanceSettings balance;
    std::optional<double> duration_s;  // recording time after set-up
    bool until_drained = false;        // end when the flow has ended
    // With until_drained and a fill known: how long a flow that stopped with less than 90 % of
    // the fill out (a clog) is waited for before the trial ends.
    double clog_wait_s = 60.0;
    // A disconnect longer than this ends the trial 'interrupted', with the samples it has: the
    // device is not tried again for ever.
    double give_up_after_s = 300.0;
    std::string db_path;
    db::TrialStart start;  // metadata (catalog ids resolved); source is set here
    std::optional<double> readability_g;
    std::string capture_path;  // also keep the raw byte stream here (docs/replay-import.md)
    bool interactive = true;   // keys and the live line, when on a terminal
    bool live_line = true;
    // Rows are committed at least this often (the most a power cut loses), by a thread of
    // their own (QueuedTrialWriter).
    std::chrono::milliseconds commit_interval{1000};
    // Events the source knows of in advance, recorded with the trial when it starts: a
    // simulated discharge's end (kind "supply_ended"), which the analysis does not take for a
    // clog.
    std::vector<db::EventRecord> source_events;
    // Why `interrupt` was set, for the trial's stop record (the CLI's: which signal came).
    InterruptReason interrupt_reason = unexplained_interrupt;
    // run_acquisition only: find the balance's line settings (baud, data bits, parity, stop bits)
    // by probing the port before the trial starts, instead of taking serial's; what was found is
    // told to `notice` (the CLI prints it on stderr) and recorded as the trial's settings.
    bool find_line_format = false;
    std::function<void(const std::string&)> notice;
};

struct AcquireResult {
    std::int64_t trial_id = 0;
    std::string uid;
    db::TrialStatus status = db::TrialStatus::recording;  // how it ended (recording: not yet)
    std::string reason;
    std::int64_t samples = 0, bad_lines = 0, header_lines = 0, events = 0;
    // Lines where the balance said it had no reading: over its capacity, or under its zero
    // range (each run of them an `overload` or `underload` event, with its end).
    std::int64_t overload_lines = 0, underload_lines = 0;
    int gaps = 0;  // disconnects survived (each a 'disconnected' and, if it came back,
                   // 'reconnected' event)
    double recording_s = 0, rate_hz = 0;
    daq::BalanceInfo balance;
    db::TrialSource source = db::TrialSource::bench;
    db::LockWaits lock_waits;  // commits that waited for another process's write lock
    // The stream's own cadence (the median interval of its first 10 lines), how often it
    // stopped while connected (no line for 3 intervals: a `stream_stalled` event, and CP sent
    // again in continuous mode), and whether the rate fell below 90 % of that cadence
    // (`rate_low`: said in the summary, an event, and a flag of the trial's analysis).
    double expected_hz = 0;
    int stalls = 0;
    bool rate_low = false;
};

// Throws daq::SetupError / std::runtime_error when set-up fails (no trial is created then), and
// db::BadInput for an unusable database. Once the trial exists, failures end it 'failed' and are
// reported in the result, not thrown. `interrupt` (set by SIGINT) ends the trial 'aborted'.
AcquireResult run_acquisition(const AcquireOptions& options, const std::atomic<bool>& interrupt);

// The same over an already open transport (options.serial then only describes it). Every wait
// and every time stamp uses the transport's clock. With `reopen`, a disconnect (EOF, EIO,
// ENODEV, a failed write) is a gap, not the end: the trial records a 'disconnected' event, calls
// `reopen` with backoff (0.25 s doubling to 1 s) until the same balance answers, restores the
// mode and records 'reconnected'. A disconnect longer than options.give_up_after_s ends the
// trial 'interrupted' with what it has. Without `reopen` a disconnect ends the trial 'failed'.
using Reopen = std::function<std::unique_ptr<daq::ByteStream>()>;
AcquireResult record_from(daq::ByteStream& port, const AcquireOptions& options,
                          const std::atomic<bool>& interrupt, const Reopen& reopen = {});

// The same, from a simulated balance served on a fresh pseudo-terminal for the duration of the
// call (options.serial.port is set to it). `port` receives the device path.
// Serves a simulated balance on a fresh pseudo-terminal for other programs (sim-scale, replay
// --to-pty): prints the device path on stdout (and `banner(path)` on stderr), makes `symlink` to
// it if given, and serves until Ctrl-C or `finished()` says so. Removes the symlink at the end.
// With `unplugs`, the device vanishes at each `at_s` (seconds since serving began) for `for_s`
// and comes back on a new pseudo-terminal behind the same symlink, as a USB adapter pulled and
// plugged in again does behind /dev/serial/by-id/. The balance itself runs on meanwhile.
struct Unplug {
    double at_s = 0, for_s = 0;
};
void serve_simulated_balance(daq::SimulatedBalance& balance, const std::string& symlink,
                             const std::function<std::string(const std::string&)>& banner,
                             const std::function<bool()>& finished,
                             const std::atomic<bool>& interrupt,
                             const std::vector<Unplug>& unplugs = {});

AcquireResult acquire_from_simulated(daq::SimulatedBalance& balance, AcquireOptions options,
                                     const std::atomic<bool>& interrupt,
                                     std::string* port = nullptr);

// The same through an in-memory stream on a simulated clock (daq/memory_stream.hpp): the same
// driver, recorder and database, as fast as the machine allows. options.serial.port is set to
// "memory".
AcquireResult acquire_from_memory(daq::SimulatedBalance& balance, AcquireOptions options,
                                  const std::atomic<bool>& interrupt);

}  // namespace siloflux::pipeline
