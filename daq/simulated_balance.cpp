#include "daq/simulated_balance.hpp"

#include <fmt/format.h>
#include <poll.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include "config.hpp"
#include "core/range.hpp"

namespace siloflux::daq {

namespace {
// The display units in the Explorer's numbering (1 = g).
const char* const display_units[] = {"mg", "g", "kg", "ct", "oz", "ozt", "lb"};

// Fault spans are (at, for) in seconds of balance time: [at, at + for).
void check_spans(const std::vector<std::pair<double, double>>& spans, const char* what) {
    for (const auto& [at, len] : spans)
        if (!(at >= 0 && len > 0))
            throw std::invalid_argument(
                fmt::format("{} needs at >= 0 and a length > 0 s, not {},{}", what, at, len));
}
bool within(const std::vector<std::pair<double, double>>& spans, double t) {
    return std::any_of(spans.begin(), spans.end(),
                       [t](const auto& s) { return t >= s.first && t < s.first + s.second; });
}
}  // namespace

void SimulatedBalanceConfig::validate() const {
    const auto& bauds = explorer_bauds();
    if (std::find(bauds.begin(), bauds.end(), line.baud) == bauds.end())
        throw std::invalid_argument(fmt::format(
            "the balance's baud rate must be one its menu offers (1200, 2400, 4800, 9600, 19200, "
            "38400), not {}",
            line.baud));
    const auto& frames = explorer_frames();
    if (std::none_of(frames.begin(), frames.end(), [&](const LineFormat& f) {
            return f.data_bits == line.data_bits && f.parity == line.parity &&
                   f.stop_bits == line.stop_bits;
        }))
        throw std::invalid_argument(fmt::format(
            "the balance's data format must be one its menu offers (8N1, 7E1, 7O1, 8E1, 8O1, "
            "7N2), not {}",
            line.frame()));
    if (!(rate_hz >= 0.5 && rate_hz <= 50.0))
        throw std::invalid_argument(fmt::format("rate must be 0.5 to 50 Hz, not {}", rate_hz));
    Range::below(0, 1, "(a fraction of the period)")
        .require<std::invalid_argument>("display phase", phase);
    if (decimals < 0 || decimals > 4)
        throw std::invalid_argument(fmt::format("decimals must be 0 to 4, not {}", decimals));
    Range::below(0, 100, "g").require<std::invalid_argument>("noise", noise_g);
    if (!(stable_band_g >= 0.0))
        throw std::invalid_argument(
            fmt::format("stable band must be >= 0 g, not {}", stable_band_g));
    if (!(capacity_g > 0.0))
        throw std::invalid_argument(fmt::format("capacity must be > 0 g, not {}", capacity_g));
    if (!(faults.junk_probability >= 0.0 && faults.junk_probability <= 1.0))
        throw std::invalid_argument(
            fmt::format("junk probability must be 0 to 1, not {}", faults.junk_probability));
    check_spans(faults.stalls, "a stall");
    check_spans(faults.pan_off, "a pan-off");
    check_spans(faults.busy, "a busy spell");
    double previous = -1;
    for (const auto& nb : faults.noise) {
        if (!(nb.at_s >= 0) || nb.length < 1 || nb.length > 100000)
            throw std::invalid_argument(
                fmt::format("a noise burst needs at >= 0 s and 1 to 100000 bytes, not {},{}",
                            nb.at_s, nb.length));
        if (!(nb.at_s > previous))
            throw std::invalid_argument(fmt::format(
                "noise bursts must come in increasing time, each after the last: {} s is not "
                "after {} s",
                nb.at_s, previous));
        previous = nb.at_s;
    }
    for (const auto& [at, unit] : faults.unit_switches) {
        if (!(at >= 0) || std::find(std::begin(display_units), std::end(display_units), unit) ==
                              std::end(display_units))
            throw std::invalid_argument(fmt::format(
                "a unit switch needs at >= 0 and one of mg, g, kg, ct, oz, ozt, lb, not {},{}", at,
                unit));
    }
}

SimulatedBalance::SimulatedBalance(MassFunction mass_g, SimulatedBalanceConfig config)
    : mass_g_(std::move(mass_g)),
      config_(std::move(config)),
      rng_(config_.seed),
      fault_rng_(config_.seed + 0x9e3779b9u) {
    config_.validate();
    display_g_ = mass_g_(0.0);
}

void SimulatedBalance::set_script(std::vector<std::pair<double, std::string>> lines, double speed,
                                  std::string uid) {
    script_uid_ = std::move(uid);
    if (!(speed > 0))
        throw std::invalid_argument(fmt::format("replay speed must be > 0, not {}", speed));
    script_ = std::move(lines);
    script_speed_ = speed;
    next_line_ = 0;
}

void SimulatedBalance::start_clock(double now_s) {
    if (origin_set_) return;
    origin_s_ = now_s;
    origin_set_ = true;
    next_tick_s_ =
        now_s + config_.phase * period_s();  // the display's slots: origin + (k + phase) / rate
    ticks_ = 0;
}

std::optional<double> SimulatedBalance::next_due_s() const {
    if (!origin_set_) return std::nullopt;
    if (script_) {
        if (!streaming_ || next_line_ >= script_->size()) return std::nullopt;
        return origin_s_ + (*script_)[next_line_].first / script_speed_;
    }
    if (!held_.empty()) return std::min(held_due_s_, next_tick_s_);
    return next_tick_s_;
}

void SimulatedBalance::update_display(double now_s) {
    double gross = mass_g_(model_time(now_s));
    display_g_ = gross - tare_g_ + config_.noise_g * noise_(rng_);
    recent_.push_back(display_g_);
    auto keep = static_cast<std::size_t>(std::max(1.0, std::round(config_.rate_hz)));
    while (recent_.size() > keep) recent_.pop_front();
}

std::string SimulatedBalance::reading_line(double t) {
    ++lines_printed_;
    last_line_good_ = false;
    const char* end = config_.faults.cr_only ? "\r" : "\r\n";
    if (within(config_.faults.busy, t)) {
        ++es_sent_;
        return std::string("ES") + end;
    }
    if (within(config_.faults.pan_off, t)) {
        ++underloads_;
        return std::string("-UL-") + end;
    }
    double gross_g = display_g_ + tare_g_;
    if (gross_g > config_.capacity_g)
        return std::string("-OL-") + end;  // the form is not documented
    auto [lo, hi] = std::minmax_element(recent_.begin(), recent_.end());
    bool stable = recent_.empty() || (*hi - *lo) <= config_.stable_band_g;
    const char* unit = display_units[std::clamp(unit_index_, 0, 6)];
    double value = display_g_ / ohaus::grams_per_unit(unit).value_or(1.0);
    int decimals = unit_index_ == 0   ? std::max(0, config_.decimals - 3)
                   : unit_index_ == 2 ? config_.decimals + 3
                                      : config_.decimals;
    std::string line = ohaus::format_weight_line(value, unit, stable, decimals, {}, config_.style);
    if (!config_.faults.garble && !config_.faults.mute) {
        ++good_lines_;
        last_line_good_ = true;
        if (config_.log_good_lines) good_log_.push_back(line);
    }
    return line + end;
}

namespace {
// Line noise: bytes that can never read as a weight (no digits) and never end a line.
constexpr char noise_bytes[] = {'\0', '\x7f', '\x1b', '#', '~', '\xff', '\xfe', '*', '!', '\x01'};
}  // namespace

std::string SimulatedBalance::noise(std::size_t n) {
    std::string out;
    out.reserve(n);
    for (std::size_t k = 0; k < n; ++k) out += noise_bytes[fault_rng_() % sizeof noise_bytes];
    return out;
}

std::string SimulatedBalance::faulty(std::string bytes) {
    if (config_.faults.mute) return {};
    if (config_.faults.garble)
        for (auto& c : bytes) c = static_cast<char>(static_cast<unsigned char>(c) | 0x80u);
    return bytes;
}

std::string SimulatedBalance::receive(std::string_view bytes, double now_s) {
    std::string out;
    commands_in_.push(bytes);
    for (auto f = commands_in_.next(); f.status != ohaus::FrameStatus::need_more;
         f = commands_in_.next())
        if (f.status == ohaus::FrameStatus::line) out += handle(f.line, now_s);
    return out;
}

std::string SimulatedBalance::handle(std::string_view command, double now_s) {
    return faulty(handle_clean(command, now_s));
}

std::string SimulatedBalance::handle_clean(std::string_view command, double now_s) {
    ++commands_;
    auto b = command.find_first_not_of(' ');
    if (b == std::string_view::npos) return {};
    auto e = command.find_last_not_of(' ');
    std::string c(command.substr(b, e - b + 1));
    std::string ok = config_.ok_responses ? "OK!\r\n" : "";
    std::string es = "ES\r\n";

    if (script_ && (c == "IP" || c == "P" || c == "SP")) {
        start_clock(now_s);
        if (script_->empty()) return es;
        std::size_t k = next_line_ > 0 ? next_line_ - 1 : 0;
        return (*script_)[k].second + "\r\n";
    }
    if (c == "IP" || c == "P" || c == "SP") {
        bool first = !origin_set_;
        start_clock(now_s);
        if (first || !ticking_) update_display(now_s);
        return reading_line(model_time(now_s));
    }
    if (c == "CP") {
        start_clock(now_s);
        streaming_ = true;
        return {};
    }
    if (c == "0P") {
        streaming_ = false;
        return ok;
    }
    if (c == "PV") {
        if (script_)  // what is replayed, and how fast: a recorder keeps both with the copy
            return fmt::format("{} REPLAY siloflux {} trial={} speed={:g}\r\n", config_.model,
                               version_string, script_uid_.empty() ? "-" : script_uid_,
                               script_speed_);
        return fmt::format("{} SIMULATED siloflux {}\r\n", config_.model, version_string);
    }
    if (c == "PSN") return config_.serial + "\r\n";
    if (c == "PU") return std::string(display_units[std::clamp(unit_index_, 0, 6)]) + "\r\n";
    if (c == "PM")
        return mode_index_ == 0 ? "Weighing\r\n" : fmt::format("Mode {}\r\n", mode_index_);
    if (c == "T" || c == "Z") {
        update_display(now_s);
        tare_g_ += display_g_;
        recent_.clear();
        update_display(now_s);
        return ok;
    }
    if (c == "ON" || c == "OFF") return ok;
    // xU, xM, xP: a number followed by the command letter.
    std::size_t digits = 0;
    while (digits < c.size() && std::isdigit(static_cast<unsigned char>(c[digits]))) ++digits;
    if (digits > 0 && digits <= 4 && digits + 1 == c.size()) {
        int x = std::stoi(c.substr(0, digits));
        char letter = c.back();
        if (letter == 'U') {
            if (x < 0 || x > 6) return es;  // units beyond lb are not simulated
            unit_index_ = x;
            return ok;
        }
        if (letter == 'M') {
            if (x < 0 || x > 14) return es;
            mode_index_ = x;
            return ok;
        }
        if (letter == 'P') {
            if (x == 0) {
                streaming_ = false;
                return ok;
            }
            return x <= 3600 ? ok : es;  // interval print: acknowledged, not simulated
        }
    }
    return es;
}

std::string SimulatedBalance::tick(double now_s) {
    if (!origin_set_) return {};
    if (script_) {
        std::string out;
        const double t = model_time(now_s) * script_speed_;
        while (streaming_ && next_line_ < script_->size() && (*script_)[next_line_].first <= t) {
            out += (*script_)[next_line_].second + "\r\n";
            ++next_line_;
            ++lines_printed_;
        }
        return out;
    }
    ticking_ = true;
    std::string early;  // the held tail of a split line, when it is due
    if (!held_.empty() && now_s >= held_due_s_) early = std::move(held_), held_.clear();
    if (now_s < next_tick_s_) return faulty(std::move(early));
    // Fixed-rate display: catch up without printing a burst of stale lines. The reading is the
    // pan's at the slot's own time, however late the host asks, so that a pseudo-terminal served
    // in real time and a memory stream on a simulated clock print the same values.
    double slot = next_tick_s_;
    while (next_tick_s_ <= now_s) {
        slot = next_tick_s_;
        ++ticks_;
        next_tick_s_ = origin_s_ + (static_cast<double>(ticks_) + config_.phase) * period_s();
    }
    const double t = model_time(slot);
    const auto& f = config_.faults;
    while (next_switch_ < f.unit_switches.size() && f.unit_switches[next_switch_].first <= t) {
        for (int k = 0; k < 7; ++k)
            if (f.unit_switches[next_switch_].second == display_units[k]) unit_index_ = k;
        ++next_switch_;
    }
    update_display(slot);
    while (next_tare_ < f.tares.size() && f.tares[next_tare_] <= t) {
        // The Tare key on the front panel: the display shows zero with the load on the pan,
        // from this slot on (as the T command does).
        tare_g_ += display_g_;
        recent_.clear();
        update_display(slot);
        ++next_tare_;
    }
    if (!streaming_) return faulty(std::move(early));
    if (within(f.stalls, t)) return faulty(std::move(early));  // it prints nothing for a while
    std::string out = std::move(early);
    if (f.junk_probability > 0 &&
        std::uniform_real_distribution<double>(0, 1)(fault_rng_) < f.junk_probability) {
        // A burst of line noise, ended as its own line.
        out += noise(1 + fault_rng_() % 12);
        out += f.cr_only ? "\r" : "\r\n";
        ++junk_bursts_;
    }
    std::string line = reading_line(t);
    if (next_noise_ < f.noise.size() && f.noise[next_noise_].at_s <= t) {
        // Unterminated noise glued to the front of this line, and the line sent in two writes
        // split at `split`: the tail 5 ms later, so that a reader gets it in a read of its own.
        const auto& nb = f.noise[next_noise_++];
        if (last_line_good_) {
            --good_lines_;
            if (config_.log_good_lines) good_log_.pop_back();
        }
        ++noisy_lines_;
        const std::size_t cut = std::min(nb.split, line.size());
        out += noise(nb.length);
        out += line.substr(0, cut);
        held_ = line.substr(cut);
        held_due_s_ = now_s + 0.005;
    } else {
        out += line;
    }
    return faulty(out);
}

namespace {

// The baud a host set on the pseudo-terminal (its termios are shared with the master side);
// 0 for a rate that is none of the usual ones.
unsigned pty_baud(int master_fd) {
    termios t{};
    if (::tcgetattr(master_fd, &t) != 0) return 0;
    static const std::pair<speed_t, unsigned> rates[] = {
        {B300, 300},       {B600, 600},       {B1200, 1200},     {B2400, 2400},   {B4800, 4800},
        {B9600, 9600},     {B19200, 19200},   {B38400, 38400},   {B57600, 57600}, {B115200, 115200},
        {B230400, 230400}, {B460800, 460800}, {B921600, 921600},
    };
    const speed_t s = ::cfgetospeed(&t);
    for (const auto& [code, baud] : rates)
        if (code == s) return baud;
    return 0;
}

}  // namespace

void serve_pty(int master_fd, SimulatedBalance& balance, const std::atomic<bool>& stop,
               std::chrono::steady_clock::time_point t0) {
    using clock = std::chrono::steady_clock;
    auto now_s = [&] { return std::chrono::duration<double>(clock::now() - t0).count(); };
    // A pty shows the host's baud but keeps 8 data bits and no parity whatever the host sets,
    // so only the baud is modelled here (the memory stream models the whole format).
    const LineFormat own = balance.line_format();
    auto host = [&] {
        LineFormat h{pty_baud(master_fd), 8, Parity::none, 1};
        return h;
    };
    auto send = [&](const std::string& bytes) {
        if (bytes.empty()) return;
        const auto h = host();
        if (h.baud == 0) return;  // a rate no UART model here knows: nothing readable arrives
        const std::string wire = uart_transfer(bytes, own, h);
        if (wire.empty()) return;
        ssize_t n = ::write(master_fd, wire.data(), wire.size());
        (void)n;  // EAGAIN: nobody reads; the line is lost, as on a real unread port
    };
    while (!stop.load()) {
        double wait_s = balance.clock_started() ? std::min(balance.period_s() / 4.0, 0.002) : 0.05;
        pollfd p{master_fd, POLLIN, 0};
        int r = ::poll(&p, 1, static_cast<int>(wait_s * 1000.0) + 1);
        if (r > 0 && (p.revents & POLLIN)) {
            char buf[256];
            ssize_t n = ::read(master_fd, buf, sizeof buf);
            const auto h = host();
            if (n > 0 && h.baud != 0)
                send(balance.receive(
                    uart_transfer(std::string_view(buf, static_cast<std::size_t>(n)), h, own),
                    now_s()));
        }
        send(balance.tick(now_s()));
    }
}

}  // namespace siloflux::daq
