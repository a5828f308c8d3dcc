// The OHAUS Explorer driver: set-up (probe, weighing mode, grams, optional tare) and the two
// acquisition modes, continuous print (CP) and polling (IP on a fixed-rate schedule).
//
// It works over any ByteStream, so the bench balance, the simulated balance on a pseudo-terminal
// and an in-memory stream take the same path.
#pragma once

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "daq/byte_stream.hpp"
#include "daq/ohaus_protocol.hpp"

namespace siloflux::daq {

enum class AcquisitionMode { continuous, poll };
const char* to_string(AcquisitionMode mode);
AcquisitionMode parse_mode(const std::string& s);  // continuous|poll; throws invalid_argument

struct BalanceSettings {
    AcquisitionMode mode = AcquisitionMode::continuous;
    std::chrono::milliseconds poll_period{100};     // poll mode: schedule-to-schedule period
    std::chrono::milliseconds setup_timeout{2000};  // per set-up exchange
    bool tare = false;                              // send T and wait for a stable zero
    std::chrono::milliseconds tare_timeout{20000};
    double zero_tolerance_g = 0.05;  // |reading| that counts as zero after a tare
    bool select_grams = true;        // send 1U (Explorer numbering: 1 = g) and check with PU
    bool select_weighing = true;     // send 0M (Explorer numbering: 0 = weighing)
};

// Thrown when set-up fails: nothing answered, the wrong thing answered, or a command was refused.
class SetupError : public std::runtime_error {
  public:
    using std::runtime_error::runtime_error;
};

// The set-up error that may be the line's setting: nothing answered PV, or bytes arrived but no
// valid line. A caller that can open the port at other settings probes them (daq/line_probe).
class NoValidAnswer : public SetupError {
  public:
    NoValidAnswer(const std::string& what, bool bytes) : SetupError(what), bytes_arrived(bytes) {}
    bool bytes_arrived;
};

struct BalanceInfo {
    std::string version;        // the PV answer (all its lines, joined by " | ")
    std::string serial;         // the PSN answer
    std::string unit;           // the PU answer after set-up
    bool simulated = false;     // the PV answer says SIMULATED (siloflux's simulated balance)
    bool replay = false;        // the PV answer says REPLAY (siloflux replaying a recorded trial)
    std::string replay_of;      // ... and the replayed trial's uid ("trial=UID"), if it says
    double replay_speed = 1.0;  // ... and how fast it plays ("speed=2"): 1 = real time
    bool lft = false;           // "LFT ON": legal-for-trade, no CP, stable-only IP
    // With `tare`: the load the tare took off, in grams, read (IP) just before T, and whether
    // that reading was stable; none when no reading came.
    std::optional<double> tared_g;
    bool tared_stable = false;
};

struct ReceivedLine {
    std::string bytes;  // the line as received, terminator removed
    ohaus::ParsedLine parsed;
    Clock::time_point t;  // host monotonic clock when the line completed
};

// Turns the chunks a transport delivers into classified, time-stamped lines: every complete
// line of each chunk at once (a line never waits for the next chunk), each stamped with its
// chunk's time. Framing is ohaus::LineFramer's, overflows included.
class LineReceiver {
  public:
    std::vector<ReceivedLine> push(std::string_view chunk, Clock::time_point t);
    void reset() { framer_.reset(); }
    // Overflows so far: each is one bad line (ohaus::LineFramer).
    std::uint64_t invalid_frames() const { return framer_.overflows(); }

  private:
    ohaus::LineFramer framer_;
};

class OhausBalance {
  public:
    OhausBalance(ByteStream& stream, BalanceSettings settings);

    // Probes the balance (PV, PSN) and prepares it. Throws SetupError with a message that names
    // the port, its format and the timeout, e.g. "no OHAUS balance answered on /dev/ttyUSB0 at
    // 9600 8N1 within 2 s".
    BalanceInfo set_up();

    // Starts streaming (CP) or the poll schedule (IP every poll_period from now).
    void start();

    // Waits until `deadline` at most and returns every complete line received (possibly none).
    // In poll mode sends IP whenever its slot comes. Throws Disconnected.
    std::vector<ReceivedLine> receive(Clock::time_point deadline);

    // Every complete line already received by the transport, without waiting for more and
    // without sending anything (no poll): what arrived up to now, read at the end of a trial.
    // Throws Disconnected.
    std::vector<ReceivedLine> drain();

    // Stops streaming (0P). Best effort: never throws.
    void stop() noexcept;

    // After a disconnect: talk through `stream` (the port opened again) from now on. Partial
    // lines of the old stream are dropped; call set_up() and start() to restore the mode.
    void rebind(ByteStream& stream);

    std::uint64_t invalid_frames() const { return framer_.invalid_frames(); }
    std::uint64_t polls_sent() const { return polls_sent_; }
    std::uint64_t polls_missed() const { return polls_missed_; }
    std::uint64_t bytes_received() const { return bytes_received_; }
    const BalanceSettings& settings() const { return settings_; }

  private:
    // Reads once (up to `timeout`) and appends completed lines to `out`.
    void read_into(std::vector<ReceivedLine>& out, std::chrono::milliseconds timeout);
    // Sends a command and collects the answer: lines until `quiet` passes without a new one,
    // after the first. Gives up after `timeout` with no line at all (returns empty).
    std::vector<ReceivedLine> exchange(const std::string& command,
                                       std::chrono::milliseconds timeout,
                                       std::chrono::milliseconds quiet);
    // For commands answered with OK! (or nothing, when the balance's OK! response is off).
    void command_expect_ok(const std::string& command, const std::string& what);
    void tare_and_wait(BalanceInfo& info);

    ByteStream* stream_;
    BalanceSettings settings_;
    LineReceiver framer_;
    Clock::time_point next_poll_{};
    bool started_ = false;
    std::uint64_t polls_sent_ = 0, polls_missed_ = 0, bytes_received_ = 0;
};

}  // namespace siloflux::daq
