// A simulated OHAUS Explorer balance: the device side of the protocol, for CI and for trying the
// set-up without hardware. It answers the driver's commands as an EX-series balance does and
// prints its readings in the manual's line format. The mass on the pan comes from a function of
// time supplied by the caller (an analytic discharge, the DEM, a replay).
//
// The state machine is pure (commands and clock ticks in, bytes out); serve_pty() runs it on a
// pseudo-terminal in real time.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <optional>
#include <random>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "daq/ohaus_protocol.hpp"
#include "daq/uart.hpp"

namespace siloflux::daq {

// Faults a bench throws at the serial line, for the reliability tests (docs/reliability.md).
// Times are the balance's model time (s since its clock started).
struct LineFaults {
    double junk_probability = 0;  // before a reading line, a burst of line noise (its own line)
    bool cr_only = false;         // lines end with CR only
    std::vector<std::pair<double, double>> stalls;  // [at, at + for): no lines printed
    std::vector<std::pair<double, std::string>>
        unit_switches;  // at t the display switches to this unit
    bool garble =
        false;  // every byte with its high bit set: bytes arrive, never a line (a wrong baud)
    bool mute = false;  // nothing answers, nothing is printed (a wrong port, a balance off)
    // [at, at + for): the pan is lifted off: the balance shows underload and prints "-UL-"
    // (the form is not documented, like "-OL-": both are kept raw and recorded as events).
    std::vector<std::pair<double, double>> pan_off;
    // [at, at + for): the balance is busy (a menu open, a calibration): it answers and prints
    // "ES" instead of readings.
    std::vector<std::pair<double, double>> busy;
    // At the first reading at or after `at_s`: `length` bytes of noise without a line end glued
    // to the front of the reading line, which is sent in two writes split after its first
    // `split` bytes (a cable glitch, a balance printing while it powers up). Noise longer than
    // the framer's longest line (ohaus::max_line_bytes) overflows it; a shorter one makes the
    // line unreadable. Either way the line is damaged: one bad line, never a reading.
    struct NoiseBurst {
        double at_s = 0;
        std::size_t length = 0, split = 0;
    };
    std::vector<NoiseBurst> noise;  // in increasing at_s
    // The Tare key pressed on the front panel at these times (increasing): the reading falls by
    // the load; nothing is sent over the line for it.
    std::vector<double> tares;
};

struct SimulatedBalanceConfig {
    double rate_hz = 10.0;  // display updates per second = CP lines per second
    // Where the display's slots fall: at (k + phase) / rate after the clock started. A real
    // balance's display runs on its own clock, out of step with the host's polls; half a period
    // keeps a poll (sent on the host's schedule from the same start) from racing a slot, which
    // would hand it the reading of one slot or the next at random.
    double phase = 0.5;
    int decimals = 2;             // 0.01 g readability
    double noise_g = 0.01;        // standard deviation of the reading noise
    double stable_band_g = 0.05;  // '?' while the reading moved more than this in the last second
    double capacity_g = 6200.0;   // above it the balance prints the overload line
    ohaus::LineStyle style = ohaus::LineStyle::manual;
    std::string model = "EX602";
    std::string serial = "SIM-0000001";
    bool ok_responses = true;  // answer set/action commands with OK! (the balance's xRL setting)
    std::uint64_t seed = 1;
    // The balance's RS-232 setting (its menu): a host at another one receives what a UART at that
    // setting makes of these bytes (daq/uart.hpp), and the balance what it makes of the host's.
    // One of explorer_bauds() and explorer_frames().
    LineFormat line;
    LineFaults faults;
    // Keep the text of every intact reading line sent (good_lines()), for tests that compare the
    // stored samples with what was sent.
    bool log_good_lines = false;

    void validate() const;  // throws std::invalid_argument naming the field
};

class SimulatedBalance {
  public:
    // `mass_g(t)`: gross mass on the pan in grams, t in seconds since the clock started. The
    // clock starts at the first print command (CP or IP) after power-up, i.e. when a client
    // starts acquiring; before that the pan holds mass_g(0).
    using MassFunction = std::function<double(double t_s)>;

    SimulatedBalance(MassFunction mass_g, SimulatedBalanceConfig config);

    // Replay mode: instead of readings of the mass function, stream these lines (terminator
    // removed) at their times (s since the clock started) divided by `speed`; PV says REPLAY,
    // with the replayed trial's uid and the speed ("EX602 REPLAY siloflux 0.1.0 trial=UID
    // speed=2"), so that a recorder can mark what it records as a copy.
    void set_script(std::vector<std::pair<double, std::string>> lines, double speed,
                    std::string uid = {});
    bool script_done() const { return script_ && next_line_ >= script_->size(); }

    // Bytes from the host, at host time `now_s` (any monotonic origin): framed into command
    // lines (ohaus::LineFramer, so a command split across reads still counts once). Returns the
    // bytes to send back (possibly empty).
    std::string receive(std::string_view bytes, double now_s);
    // One command line from the host (terminator removed), at host time `now_s` (any monotonic
    // origin). Returns the bytes to send back (possibly empty).
    std::string handle(std::string_view command, double now_s);
    // Advances the display to `now_s`. Returns the CP line to send (with CR LF), or empty.
    std::string tick(double now_s);
    // Seconds between display updates.
    double period_s() const { return 1.0 / config_.rate_hz; }
    // Host time at which tick() next has something to do (a display slot, or the next scripted
    // line while streaming); none before the clock has started or after the script's end.
    std::optional<double> next_due_s() const;

    bool streaming() const { return streaming_; }
    const LineFormat& line_format() const { return config_.line; }
    bool clock_started() const { return origin_set_; }
    std::uint64_t lines_printed() const { return lines_printed_; }
    // Reading lines sent intact (weights, not overload lines, not garbled): what a recorder must
    // store as samples, one for one.
    std::uint64_t good_lines_sent() const { return good_lines_; }
    std::uint64_t junk_bursts_sent() const { return junk_bursts_; }
    // Reading lines damaged by a noise burst (LineFaults::noise).
    std::uint64_t noisy_lines_sent() const { return noisy_lines_; }
    // With config.log_good_lines: the intact reading lines sent, without their terminator.
    const std::vector<std::string>& good_lines() const { return good_log_; }
    std::uint64_t underload_lines_sent() const { return underloads_; }
    std::uint64_t es_lines_sent() const { return es_sent_; }
    std::uint64_t commands_received() const { return commands_; }

  private:
    double model_time(double now_s) const { return origin_set_ ? now_s - origin_s_ : 0.0; }
    void update_display(double now_s);
    std::string reading_line(double t);  // t: model time of the reading
    void start_clock(double now_s);

    MassFunction mass_g_;
    SimulatedBalanceConfig config_;
    std::mt19937_64 rng_;
    std::normal_distribution<double> noise_{0.0, 1.0};
    double origin_s_ = 0.0;
    bool origin_set_ = false;
    bool streaming_ = false;
    double next_tick_s_ = 0.0;
    std::uint64_t ticks_ = 0;  // display slots passed since the clock started
    bool ticking_ = false;
    double tare_g_ = 0.0;
    int unit_index_ = 1;         // Explorer numbering: 1 = g
    int mode_index_ = 0;         // 0 = weighing
    double display_g_ = 0.0;     // the displayed gross-minus-tare reading, in g
    std::deque<double> recent_;  // displayed readings over the last second
    std::uint64_t lines_printed_ = 0, commands_ = 0, good_lines_ = 0, junk_bursts_ = 0,
                  underloads_ = 0, es_sent_ = 0;
    std::mt19937_64 fault_rng_;
    ohaus::LineFramer commands_in_;
    std::size_t next_switch_ = 0;
    std::string faulty(std::string bytes);  // applies garble / mute to what goes out
    std::string noise(std::size_t n);       // n bytes of line noise, never a CR or LF
    bool last_line_good_ = false;           // reading_line() just made an intact reading
    std::uint64_t noisy_lines_ = 0;
    std::vector<std::string> good_log_;
    std::size_t next_noise_ = 0;
    std::size_t next_tare_ = 0;
    std::string held_;  // the tail of a split line, sent at held_due_s_
    double held_due_s_ = 0;
    std::string handle_clean(std::string_view command, double now_s);
    std::optional<std::vector<std::pair<double, std::string>>> script_;
    double script_speed_ = 1.0;
    std::string script_uid_;
    std::size_t next_line_ = 0;
};

// Runs the balance on the master side of a pseudo-terminal until `stop` becomes true.
// Lines the client does not read are dropped once the terminal's buffer is full, as a real
// balance goes on printing to an unread port.
// The balance's host clock counts from `t0`: a balance served again on a new pseudo-terminal
// (an unplug) keeps its clock when given the same t0.
void serve_pty(int master_fd, SimulatedBalance& balance, const std::atomic<bool>& stop,
               std::chrono::steady_clock::time_point t0 = std::chrono::steady_clock::now());

}  // namespace siloflux::daq
