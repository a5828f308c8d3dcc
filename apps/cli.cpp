// The CLI's shared pieces: the signal flag, --db, the recorded command line, "a,b" pairs.
#include <fmt/format.h>
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cmath>
#include <csignal>

#include "apps/cli.hpp"
#include "db/database.hpp"

namespace siloflux::app {

std::atomic<bool> interrupted{false};
namespace {
std::atomic<int> interrupt_signal{0};
}  // namespace
std::string command_line;

namespace {
extern "C" void on_signal(int sig) {
    interrupt_signal.store(sig);
    interrupted.store(true);
}
}  // namespace

void install_signal_handlers() {
    struct sigaction sa {};
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, nullptr);
    sigaction(SIGTERM, &sa, nullptr);
}

std::string interrupt_reason() {
    return interrupt_signal.load() == SIGTERM ? "ended by SIGTERM (a service manager, kill, a "
                                                "shutdown)"
                                              : "the operator pressed Ctrl-C";
}

db::Database open_for_reading(const std::string& path) {
    auto note = [&](const db::Database& d) {
        static bool said = false;
        if (d.immutable() && !said) {
            fmt::print(stderr,
                       "siloflux: {} is in a folder that may not be written: reading it as it is "
                       "(nothing is written)\n",
                       path);
            said = true;
        }
    };
    try {
        db::Database d(path, db::OpenMode::read_only);
        note(d);
        return d;
    } catch (const db::OlderSchema&) {
        { db::Database upgrade(path, db::OpenMode::existing); }  // refused where read-only
        db::Database d(path, db::OpenMode::read_only);
        note(d);
        return d;
    }
}

void add_db_option(CLI::App* cmd, std::string& path) {
    path = db::default_database_path();
    cmd->add_option("--db", path, "the trial database (SQLite file)")
        ->capture_default_str()
        ->envname("SILOFLUX_DB");
}

std::pair<double, double> parse_pair(const std::string& text, const std::string& what) {
    auto comma = text.find(',');
    try {
        if (comma == std::string::npos) throw std::invalid_argument("no comma");
        std::size_t a = 0, b = 0;
        double x = std::stod(text.substr(0, comma), &a);
        double y = std::stod(text.substr(comma + 1), &b);
        if (a != comma || b != text.size() - comma - 1) throw std::invalid_argument("trailing");
        return {x, y};
    } catch (const std::exception&) {
        throw UsageError(
            fmt::format("{} takes two numbers separated by a comma, like 0.5,2; "
                        "not '{}'",
                        what, text));
    }
}

namespace {
int decimals_for_two_digits(double x) {
    if (!(std::abs(x) > 0) || !std::isfinite(x)) return 6;
    return std::clamp(1 - static_cast<int>(std::floor(std::log10(std::abs(x)))), 0, 15);
}
}  // namespace

std::string two_digits(double x) { return fmt::format("{:.{}f}", x, decimals_for_two_digits(x)); }

std::string value_with_error(double value, double se) {
    if (!std::isfinite(se)) return fmt::format("{:.6g} ± (unknown)", value);
    if (!(se > 0)) return fmt::format("{:.6g} ± 0", value);
    const int d = decimals_for_two_digits(se);
    return fmt::format("{:.{}f} ± {:.{}f}", value, d, se, d);
}

void WindowArgs::add(CLI::App* c) {
    c->add_option("--window-kg", window_kg,
                  "mass window: discharged mass from,to in kg (default: each trial's own: 0.5,2 "
                  "for the bench, 0.5,2.5 for a simulated trial)");
    c->add_option("--time-window", time_window,
                  "time window for small fluxes: delay after the opening,length in s (default: "
                  "each trial's own: 1,30 for the bench)");
}

std::optional<analysis::WindowConfig> WindowArgs::window() const {
    if (!window_kg && !time_window) return std::nullopt;
    analysis::WindowConfig w;
    if (window_kg) std::tie(w.m_lo_kg, w.m_hi_kg) = parse_pair(*window_kg, "--window-kg");
    if (time_window) std::tie(w.t_delay_s, w.t_len_s) = parse_pair(*time_window, "--time-window");
    try {
        w.validate();
    } catch (const std::invalid_argument& e) {
        throw UsageError(e.what());
    }
    return w;
}

}  // namespace siloflux::app
