#include "daq/memory_stream.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include "daq/ohaus_protocol.hpp"

namespace siloflux::daq {

MemoryBalanceStream::MemoryBalanceStream(SimulatedBalance& balance, Clock::time_point start)
    : balance_(balance), host_(balance.line_format()), start_(start), now_(start) {}

std::string MemoryBalanceStream::to_host(std::string_view bytes) const {
    return uart_transfer(bytes, balance_.line_format(), host_);
}

double MemoryBalanceStream::balance_time_s() const {
    return std::chrono::duration<double>(now_ - start_).count();
}

Clock::time_point MemoryBalanceStream::at(double balance_s) const {
    // Rounded up to the clock's tick so that at(s) is never before s (the slot is then due).
    auto d = std::chrono::duration<double>(balance_s);
    auto c = std::chrono::ceil<Clock::duration>(d);
    return start_ + c;
}

void MemoryBalanceStream::set_unplugs(std::vector<std::pair<double, double>> unplugs) {
    double end = -1;
    for (const auto& [at_s, for_s] : unplugs) {
        if (!(at_s > end) || !(for_s > 0))
            throw std::invalid_argument(
                "unplugs must be (at, for) with for > 0, each after the previous one ends");
        end = at_s + for_s;
    }
    unplugs_ = std::move(unplugs);
    next_unplug_ = 0;
}

void MemoryBalanceStream::check_plugged() const {
    if (gone_) throw Disconnected("the device went away (a simulated unplug)");
}

namespace {
// Another handle on the same in-memory device: what opening the port again gives.
class Handle final : public ByteStream {
  public:
    explicit Handle(MemoryBalanceStream& s) : s_(s) {}
    std::size_t read_some(char* buf, std::size_t n, std::chrono::milliseconds timeout) override {
        return s_.read_some(buf, n, timeout);
    }
    void write(std::string_view bytes) override { s_.write(bytes); }
    void discard_input() override { s_.discard_input(); }
    std::string describe() const override { return s_.describe(); }
    Clock::time_point now() const override { return s_.now(); }
    bool real_time() const override { return false; }
    void idle(std::chrono::milliseconds d) override { s_.idle(d); }

  private:
    MemoryBalanceStream& s_;
};
}  // namespace

std::unique_ptr<ByteStream> MemoryBalanceStream::open_at(const LineFormat& f) {
    check_plugged();
    host_ = f;
    return std::make_unique<Handle>(*this);
}

std::unique_ptr<ByteStream> MemoryBalanceStream::replug() {
    if (gone_) {
        const auto& [at_s, for_s] = unplugs_[next_unplug_ - 1];
        if (balance_time_s() < at_s + for_s) throw Disconnected("no such device (still unplugged)");
        gone_ = false;
    }
    return std::make_unique<Handle>(*this);
}

void MemoryBalanceStream::advance_to(Clock::time_point until, bool stop_on_output) {
    for (;;) {
        if (!gone_ && next_unplug_ < unplugs_.size()) {  // the pull, between two lines
            const auto pull = at(unplugs_[next_unplug_].first);
            if (pull <= until && (!balance_.next_due_s() || at(*balance_.next_due_s()) >= pull)) {
                now_ = std::max(now_, pull);
                gone_ = true;
                ++next_unplug_;
                if (stop_on_output) return;
            }
        }
        auto due = balance_.next_due_s();
        if (!due) break;
        auto t = std::max(now_, at(*due));
        if (t > until) break;
        now_ = t;
        // The slot's own time: the clock's rounding to whole nanoseconds must not leave it
        // a hair short of due (tick() would then do nothing and this loop never end).
        const auto good_before = balance_.good_lines_sent();
        auto line = balance_.tick(std::max(balance_time_s(), *due));
        if (gone_) {  // printed to nobody
            unheard_ += balance_.good_lines_sent() - good_before;
            continue;
        }
        outbox_ += to_host(line);
        if (stop_on_output && !outbox_.empty()) return;
    }
    now_ = std::max(now_, until);
}

std::size_t MemoryBalanceStream::read_some(char* buf, std::size_t n,
                                           std::chrono::milliseconds timeout) {
    if (outbox_.empty()) {
        check_plugged();
        advance_to(now_ + timeout, true);
    }
    if (outbox_.empty()) check_plugged();
    std::size_t k = std::min({n, outbox_.size(), max_read_});
    std::memcpy(buf, outbox_.data(), k);
    outbox_.erase(0, k);
    return k;
}

void MemoryBalanceStream::write(std::string_view bytes) {
    check_plugged();
    const auto heard = uart_transfer(bytes, host_, balance_.line_format());
    outbox_ += to_host(balance_.receive(heard, balance_time_s()));
}

}  // namespace siloflux::daq
