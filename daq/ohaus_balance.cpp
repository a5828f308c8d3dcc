#include "daq/ohaus_balance.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <sstream>

namespace siloflux::daq {

using namespace std::chrono_literals;
using std::chrono::duration_cast;
using std::chrono::milliseconds;

const char* to_string(AcquisitionMode mode) {
    return mode == AcquisitionMode::continuous ? "continuous" : "poll";
}

AcquisitionMode parse_mode(const std::string& s) {
    if (s == "continuous") return AcquisitionMode::continuous;
    if (s == "poll") return AcquisitionMode::poll;
    throw std::invalid_argument(fmt::format("mode must be continuous or poll, not '{}'", s));
}

OhausBalance::OhausBalance(ByteStream& stream, BalanceSettings settings)
    : stream_(&stream), settings_(settings) {
    if (settings_.poll_period < 20ms || settings_.poll_period > 60s)
        throw std::invalid_argument(fmt::format("poll period must be 20 ms to 60 s, not {} ms",
                                                settings_.poll_period.count()));
}

std::vector<ReceivedLine> LineReceiver::push(std::string_view chunk, Clock::time_point t) {
    std::vector<ReceivedLine> out;
    framer_.push(chunk);
    for (auto frame = framer_.next(); frame.status != ohaus::FrameStatus::need_more;
         frame = framer_.next()) {
        if (frame.status != ohaus::FrameStatus::line) continue;  // counted by the framer
        auto parsed = ohaus::parse_line(frame.line);
        if (parsed.kind != ohaus::LineKind::empty)
            out.push_back({std::string(frame.line), std::move(parsed), t});
    }
    return out;
}

void OhausBalance::read_into(std::vector<ReceivedLine>& out, milliseconds timeout) {
    char chunk[512];
    std::size_t n = stream_->read_some(chunk, sizeof chunk, std::max(timeout, 0ms));
    if (n == 0) return;
    bytes_received_ += n;
    auto lines = framer_.push(std::string_view(chunk, n), stream_->now());
    for (auto& l : lines) out.push_back(std::move(l));
}

std::vector<ReceivedLine> OhausBalance::exchange(const std::string& command, milliseconds timeout,
                                                 milliseconds quiet) {
    stream_->write(command);
    std::vector<ReceivedLine> lines;
    const auto give_up = stream_->now() + timeout;
    auto quiet_until = give_up;
    for (;;) {
        auto now = stream_->now();
        auto until = lines.empty() ? give_up : std::min(give_up, quiet_until);
        if (now >= until) break;
        std::size_t before = lines.size();
        read_into(lines, duration_cast<milliseconds>(until - now) + 1ms);
        if (lines.size() > before) quiet_until = stream_->now() + quiet;
    }
    return lines;
}

void OhausBalance::command_expect_ok(const std::string& command, const std::string& what) {
    auto lines = exchange(command, 500ms, 100ms);
    for (const auto& l : lines) {
        if (l.parsed.kind == ohaus::LineKind::error)
            throw SetupError(fmt::format("the balance on {} refused {} ({}): it answered ES",
                                         stream_->describe(), command.substr(0, command.size() - 2),
                                         what));
    }
    // OK! or silence (the balance's OK! response can be switched off with 0RL) both pass.
}

namespace {
std::string join_text(const std::vector<ReceivedLine>& lines) {
    std::string s;
    for (const auto& l : lines) {
        if (l.parsed.kind == ohaus::LineKind::ok || l.parsed.kind == ohaus::LineKind::weight)
            continue;
        if (!s.empty()) s += " | ";
        s += l.parsed.text;
    }
    return s;
}

bool contains_nocase(std::string hay, std::string needle) {
    auto lower = [](std::string& x) {
        std::transform(x.begin(), x.end(), x.begin(),
                       [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    };
    lower(hay);
    lower(needle);
    return hay.find(needle) != std::string::npos;
}
}  // namespace

BalanceInfo OhausBalance::set_up() {
    const double timeout_s = static_cast<double>(settings_.setup_timeout.count()) / 1000.0;
    stream_->discard_input();
    framer_.reset();
    // A balance left streaming by an earlier session keeps printing: stop it and drain.
    stream_->write(ohaus::cmd_stop_print());
    std::vector<ReceivedLine> drained;
    const auto drain_until = stream_->now() + 300ms;
    while (stream_->now() < drain_until)
        read_into(drained, duration_cast<milliseconds>(drain_until - stream_->now()) + 1ms);
    framer_.reset();
    const auto bytes_before = bytes_received_;
    const auto invalid_before = framer_.invalid_frames();

    BalanceInfo info;
    auto pv = exchange(ohaus::cmd_print_version(), settings_.setup_timeout, 200ms);
    std::erase_if(pv, [](const ReceivedLine& l) {
        return l.parsed.kind == ohaus::LineKind::weight || l.parsed.kind == ohaus::LineKind::ok;
    });
    if (pv.empty()) {
        if (bytes_received_ > bytes_before || framer_.invalid_frames() > invalid_before)
            throw NoValidAnswer(
                fmt::format(
                    "bytes arrive on {} but no valid answer to PV within {:g} s: check the baud "
                    "rate, data bits and parity against the balance's RS-232 menu",
                    stream_->describe(), timeout_s),
                true);
        throw NoValidAnswer(
            fmt::format("no OHAUS balance answered on {} within {:g} s (is it on, RS-232 enabled "
                        "in its menu, and the cable a straight one?)",
                        stream_->describe(), timeout_s),
            false);
    }
    // A real answer is text (a header-like line) or ES (a balance that does not know PV), in
    // clean ASCII. Lines of noise, or text with bytes dropped or changed, mean the line's
    // setting does not match the balance's.
    bool answered = std::any_of(pv.begin(), pv.end(), [](const ReceivedLine& l) {
        return (l.parsed.kind == ohaus::LineKind::header ||
                l.parsed.kind == ohaus::LineKind::error) &&
               std::all_of(l.bytes.begin(), l.bytes.end(),
                           [](char c) { return c >= 0x20 && c <= 0x7e; });
    });
    if (!answered)
        throw NoValidAnswer(
            fmt::format("bytes arrive on {} but no valid line: check baud and parity (first line: "
                        "'{}')",
                        stream_->describe(), ohaus::escape_raw(pv.front().bytes)),
            true);
    info.version = join_text(pv);
    info.replay = contains_nocase(info.version, "replay");
    info.simulated = !info.replay && contains_nocase(info.version, "simulated");
    if (info.replay) {  // "... REPLAY siloflux 0.1.0 trial=UID speed=2"
        std::istringstream words(info.version);
        for (std::string w; words >> w;) {
            if (w.rfind("trial=", 0) == 0 && w.size() > 6 && w != "trial=-")
                info.replay_of = w.substr(6);
            if (w.rfind("speed=", 0) == 0) {
                double v = 0;
                auto [p, ec] = std::from_chars(w.data() + 6, w.data() + w.size(), v);
                if (ec == std::errc{} && p == w.data() + w.size() && v > 0 && std::isfinite(v))
                    info.replay_speed = v;
            }
        }
    }
    info.lft = contains_nocase(info.version, "LFT ON");

    auto psn = exchange(ohaus::cmd_print_serial(), settings_.setup_timeout, 200ms);
    info.serial = join_text(psn);
    if (info.serial == "ES") info.serial.clear();

    if (info.lft && settings_.mode == AcquisitionMode::continuous)
        throw SetupError(fmt::format(
            "the balance on {} has LFT ON: it does not print continuously (CP); use --mode poll",
            stream_->describe()));

    if (settings_.select_weighing)
        command_expect_ok(ohaus::cmd_set_mode(ohaus::Mode::weighing), "weighing mode");
    if (settings_.select_grams) {
        command_expect_ok(ohaus::cmd_set_unit(ohaus::Unit::g), "grams");
        auto pu = exchange(ohaus::cmd_print_unit(), settings_.setup_timeout, 150ms);
        for (const auto& l : pu) {
            if (l.parsed.kind == ohaus::LineKind::header ||
                l.parsed.kind == ohaus::LineKind::unknown) {
                info.unit = l.parsed.text;
                break;
            }
        }
        if (info.unit != "g")
            throw SetupError(fmt::format(
                "the balance on {} reports unit '{}' after 1U (grams); is it an Explorer? (other "
                "OHAUS families number units differently)",
                stream_->describe(), info.unit));
    }
    if (settings_.tare) tare_and_wait(info);
    framer_.reset();
    return info;
}

void OhausBalance::tare_and_wait(BalanceInfo& info) {
    // What is on the pan before the tare: kept, so that the trial says what was tared.
    for (const auto& l : exchange(ohaus::cmd_immediate_print(), 1000ms, 50ms)) {
        if (!l.parsed.weight) continue;
        if (auto g = ohaus::to_grams(l.parsed.weight->value, l.parsed.weight->unit)) {
            info.tared_g = *g;
            info.tared_stable = l.parsed.weight->stable;
        }
    }
    command_expect_ok(ohaus::cmd_tare(), "tare");
    const auto give_up = stream_->now() + settings_.tare_timeout;
    std::string last = "no reading";
    while (stream_->now() < give_up) {
        auto lines = exchange(ohaus::cmd_immediate_print(), 1000ms, 50ms);
        for (const auto& l : lines) {
            if (!l.parsed.weight) continue;
            const auto& w = *l.parsed.weight;
            last = l.parsed.text;
            auto g = ohaus::to_grams(w.value, w.unit);
            if (w.stable && g && std::abs(*g) <= settings_.zero_tolerance_g) return;
        }
        stream_->idle(100ms);
    }
    throw SetupError(fmt::format(
        "the balance on {} did not settle at a stable zero within {} s after the tare (last "
        "reading: {})",
        stream_->describe(), settings_.tare_timeout.count() / 1000, last));
}

void OhausBalance::start() {
    framer_.reset();
    started_ = true;
    if (settings_.mode == AcquisitionMode::continuous) {
        stream_->write(ohaus::cmd_continuous_print());
    } else {
        next_poll_ = stream_->now();
    }
}

std::vector<ReceivedLine> OhausBalance::receive(Clock::time_point deadline) {
    std::vector<ReceivedLine> out;
    for (;;) {
        auto now = stream_->now();
        if (started_ && settings_.mode == AcquisitionMode::poll && now >= next_poll_) {
            stream_->write(ohaus::cmd_immediate_print());
            ++polls_sent_;
            next_poll_ += settings_.poll_period;
            // Fixed-rate schedule: a slot that has already passed is skipped, not sent late.
            while (next_poll_ <= now) {
                next_poll_ += settings_.poll_period;
                ++polls_missed_;
            }
        }
        auto until = deadline;
        if (started_ && settings_.mode == AcquisitionMode::poll)
            until = std::min(until, next_poll_);
        if (until <= now) {
            if (now >= deadline) return out;
            continue;
        }
        read_into(out, duration_cast<milliseconds>(until - now) + 1ms);
        if (!out.empty() || stream_->now() >= deadline) return out;
    }
}

std::vector<ReceivedLine> OhausBalance::drain() {
    std::vector<ReceivedLine> out;
    // A read of 1 ms returns at once what is buffered; it stops when nothing more is. At most
    // 64 reads: a balance streaming faster than it can be read does not hold the trial open.
    for (int k = 0; k < 64; ++k) {
        const auto before = bytes_received_;
        read_into(out, 1ms);
        if (bytes_received_ == before) break;
    }
    return out;
}

void OhausBalance::rebind(ByteStream& stream) {
    stream_ = &stream;
    framer_.reset();
    started_ = false;
}

void OhausBalance::stop() noexcept {
    try {
        stream_->write(ohaus::cmd_stop_print());
    } catch (...) {
    }
    started_ = false;
}

}  // namespace siloflux::daq
