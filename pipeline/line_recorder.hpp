// Stores the classified lines of one trial, whatever their source (the serial driver, a raw
// capture, a replay, an import): weight lines as samples, the others as raw lines; counts them.
#pragma once

#include <cstdint>
#include <deque>
#include <optional>
#include <string>

#include "daq/ohaus_protocol.hpp"
#include "db/trials.hpp"

namespace siloflux::pipeline {

class LineRecorder {
  public:
    LineRecorder(db::TrialSink& writer, double wall0_unix_s, std::string unit)
        : writer_(writer), wall0_(wall0_unix_s), last_unit_(std::move(unit)) {}

    // One line (terminator removed) at t_s after the start of recording. Returns the reading in
    // grams for a weight line in a mass unit.
    std::optional<double> record(double t_s, const std::string& bytes,
                                 const daq::ohaus::ParsedLine& parsed);
    // Junk the framer discarded (over-long runs without a terminator): bad lines too.
    void add_invalid(std::uint64_t n) { bad_lines += static_cast<std::int64_t>(n); }

    std::int64_t samples = 0, bad_lines = 0, header_lines = 0, events = 0;
    // Overload and underload lines (the balance's own word that it has no reading: not bad
    // lines, and never samples), and whether the last line that was not empty was one.
    std::int64_t overload_lines = 0, underload_lines = 0;
    daq::ohaus::LineKind load_state() const { return state_; }
    double wall0() const { return wall0_; }  // the wall clock at t = 0 (unix s)

  private:
    db::TrialSink& writer_;
    double wall0_;
    std::string last_unit_;
    // An overload or underload run: its kind (weight: none), start and lines.
    daq::ohaus::LineKind state_ = daq::ohaus::LineKind::weight;
    double state_since_s_ = 0;
    std::int64_t state_lines_ = 0;
    void end_load_state(double t_s);
    // The last readings in grams, for the noise a tare's fall is measured against.
    std::deque<double> recent_g_;
    void check_tare(double t_s, double grams, const std::string& legend);
};

// A copy's events (a replay, a reparse, an import): the original's operator marks, clogs,
// disconnects and the rest, on the copy's clock (t / time_scale), their notes as they were (the
// copy's trial says what it copies). The recorder's own events (recording_started,
// recording_ended, database_waits, recovered, and unit_change, overload and underload with
// their ends, and tare_step, which the copy's recorder makes again from the lines) are left out.
// Returns how many were copied.
int copy_trial_events(const std::vector<db::EventRecord>& events, db::TrialSink& sink,
                      double time_scale);

// A raw capture file (docs/replay-import.md): the bytes as the port delivered them, with host
// times, so that a trial can be parsed again by a later parser.
//   # siloflux capture 1 <key=value ...>
//   R <t_s> <escaped bytes>     bytes received
//   S <t_s> <escaped bytes>     bytes sent
//   E <t_s> <event>             e.g. recording_started
// t_s: seconds on the host's monotonic clock since the capture began.
class CaptureFile {
  public:
    explicit CaptureFile(const std::string& path, const std::string& header);  // throws
    void received(double t_s, std::string_view bytes) {
        put('R', t_s, daq::ohaus::escape_raw(bytes));
    }
    void sent(double t_s, std::string_view bytes) { put('S', t_s, daq::ohaus::escape_raw(bytes)); }
    void event(double t_s, const std::string& what) { put('E', t_s, what); }
    void flush();

  private:
    void put(char kind, double t_s, const std::string& text);
    struct Impl;
    std::shared_ptr<Impl> impl_;
};

}  // namespace siloflux::pipeline
