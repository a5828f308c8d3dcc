#include "daq/memory_stream.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "daq/ohaus_protocol.hpp"

namespace siloflux::daq {

MemoryBalanceStream::MemoryBalanceStream(SimulatedBalance& balance, Clock::time_point start)
    : balance_(balance), start_(start), now_(start) {}

double MemoryBalanceStream::balance_time_s() const {
    return std::chrono::duration<double>(now_ - start_).count();
}

Clock::time_point MemoryBalanceStream::at(double balance_s) const {
    // Rounded up to the clock's tick so that at(s) is never before s (the slot is then due).
    auto d = std::chrono::duration<double>(balance_s);
    auto c = std::chrono::ceil<Clock::duration>(d);
    return start_ + c;
}

void MemoryBalanceStream::advance_to(Clock::time_point until, bool stop_on_output) {
    for (;;) {
        auto due = balance_.next_due_s();
        if (!due) break;
        auto t = std::max(now_, at(*due));
        if (t > until) break;
        now_ = t;
        // The slot's own time: the clock's rounding to whole nanoseconds must not leave it
        // a hair short of due (tick() would then do nothing and this loop never end).
        outbox_ += balance_.tick(std::max(balance_time_s(), *due));
        if (stop_on_output && !outbox_.empty()) return;
    }
    now_ = std::max(now_, until);
}

std::size_t MemoryBalanceStream::read_some(char* buf, std::size_t n, std::chrono::milliseconds timeout) {
    if (outbox_.empty()) advance_to(now_ + timeout, true);
    std::size_t k = std::min({n, outbox_.size(), max_read_});
    std::memcpy(buf, outbox_.data(), k);
    outbox_.erase(0, k);
    return k;
}

void MemoryBalanceStream::write(std::string_view bytes) {
    inbox_.append(bytes);
    for (;;) {
        auto f = ohaus::next_frame(inbox_);
        if (f.status == ohaus::FrameStatus::need_more) break;
        if (f.status == ohaus::FrameStatus::line) outbox_ += balance_.handle(f.line, balance_time_s());
        inbox_.erase(0, f.consumed);
    }
}

}  // namespace siloflux::daq
