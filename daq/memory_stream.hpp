// An in-memory byte stream to a simulated balance, on a simulated clock.
//
// The driver talks to it exactly as to a serial port; the difference is time. Whenever the driver
// waits for bytes, the stream moves its clock forward to the balance's next display slot (or to
// the end of the wait) instead of sleeping, so a ten-minute trial records in well under a second
// and every line is stamped with its slot's exact time. The pseudo-terminal path runs the same
// balance in real time; for the same seed both store the same lines (tests/test_driver.cpp).
#pragma once

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "daq/byte_stream.hpp"
#include "daq/simulated_balance.hpp"

namespace siloflux::daq {

class MemoryBalanceStream final : public ByteStream {
  public:
    // The simulated clock starts at `start` (any time point; the host's now() by default).
    explicit MemoryBalanceStream(SimulatedBalance& balance, Clock::time_point start = Clock::now());

    std::size_t read_some(char* buf, std::size_t n, std::chrono::milliseconds timeout) override;
    void write(std::string_view bytes) override;
    void discard_input() override { outbox_.clear(); }
    std::string describe() const override {
        return "an in-memory simulated balance (simulated clock)";
    }
    Clock::time_point now() const override { return now_; }
    bool real_time() const override { return false; }
    void idle(std::chrono::milliseconds d) override { advance_to(now_ + d, false); }

    // Seconds on the balance's side of the line (since the stream was made).
    double balance_time_s() const;
    // At most this many bytes per read: lines split across reads, as a slow UART delivers them.
    void set_max_read(std::size_t n) { max_read_ = n ? n : 1; }

    // The host's side of the line at another setting than the balance's own (config.line): the
    // bytes each way go through the UART model (daq/uart.hpp), as on a real line. By default the
    // two match.
    void set_host_format(const LineFormat& f) { host_ = f; }
    const LineFormat& host_format() const { return host_; }
    // The device opened again at `f` (a probe's next try): a handle on this stream.
    std::unique_ptr<ByteStream> open_at(const LineFormat& f);

    // Simulated unplugs: from balance time `at` for `for` seconds the device is gone. The pull
    // falls between two lines: what the balance printed before it is still read, then every read
    // and write throws Disconnected and what the balance prints meanwhile goes nowhere. replug()
    // opens the device again (a new handle on this stream, as the recorder's reopen gives) and
    // throws while the device is still away. Each (at, for) must start after the previous ends.
    void set_unplugs(std::vector<std::pair<double, double>> unplugs);
    std::unique_ptr<ByteStream> replug();
    // Reading lines the balance printed while unplugged (sent, but to nobody).
    std::uint64_t good_lines_unheard() const { return unheard_; }

  private:
    // Moves the clock to `until`, running every display slot on the way. With `stop_on_output`,
    // stops at the first slot that prints something.
    void advance_to(Clock::time_point until, bool stop_on_output);
    Clock::time_point at(double balance_s) const;
    bool gone() const { return gone_; }
    void check_plugged() const;

    std::vector<std::pair<double, double>> unplugs_;
    std::size_t next_unplug_ = 0;
    bool gone_ = false;
    std::uint64_t unheard_ = 0;

    SimulatedBalance& balance_;
    LineFormat host_;
    // What the host receives of bytes the balance sends.
    std::string to_host(std::string_view bytes) const;
    Clock::time_point start_, now_;
    std::string outbox_;
    std::size_t max_read_ = static_cast<std::size_t>(-1);
};

}  // namespace siloflux::daq
