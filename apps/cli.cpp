// The CLI's shared pieces: the signal flag, --db, the recorded command line, the filter and
// window options.
#include <fmt/format.h>
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cmath>
#include <csignal>

#include "apps/cli.hpp"
#include "db/database.hpp"
#include "pipeline/filter_args.hpp"
#include "report/report.hpp"

namespace siloflux::app {

std::string shell_quote(const std::string& s) {
    const bool plain = !s.empty() && s.find_first_not_of(
                                         "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                                         "0123456789-_./=,:+@%") == std::string::npos;
    if (plain) return s;
    std::string q = "'";
    for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
    return q + "'";
}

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

void add_db_option(CLI::App* cmd, std::string& path) {
    path = db::default_database_path();
    cmd->add_option("--db", path, "the trial database (SQLite file)")
        ->capture_default_str()
        ->envname("SILOFLUX_DB");
    cmd->add_flag_callback(
        "--allow-network-fs", [] { db::allow_network_filesystem(true); },
        "write a database that lies on a network filesystem (NFS, SMB, sshfs) anyway: SQLite's "
        "locking is not reliable there (docs/database.md); a local database and `sync` are safe");
}

void add_choice_option(CLI::App* cmd, const std::string& name, ChoiceSetter set,
                       const std::string& names, const std::string& shown,
                       const std::string& help) {
    cmd->add_option_function<std::string>(
           name,
           [name, names, set = std::move(set)](const std::string& v) {
               if (!set(v))
                   throw CLI::ValidationError(
                       fmt::format("{} must be {}, not '{}'", name, names, v));
           },
           help)
        ->default_str(shown);
}

CLI::Validator whole_number_check() {
    return CLI::Validator(
        [](const std::string& v) -> std::string {
            if (!v.empty() && v.size() <= 19 && v.find_first_not_of("0123456789") == v.npos)
                return {};
            return fmt::format("must be a whole number from 0 to 9999999999999999999, not '{}'", v);
        },
        "");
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
    return pipeline::window_from(window_kg, time_window);
}

void add_filter_options(CLI::App* c, pipeline::FilterArgs& f, bool with_status_and_excluded) {
    c->add_option("--grain", f.grain, "grain batch name");
    c->add_option("--d", f.d, "grain diameter in mm (within the batch's std. deviation)");
    c->add_option("--D", f.D, "aperture diameter in mm");
    c->add_option("--D-min", f.D_min, "smallest aperture diameter, mm");
    c->add_option("--D-max", f.D_max, "largest aperture diameter, mm");
    c->add_option("--ratio-min", f.ratio_min, "smallest D/d");
    c->add_option("--ratio-max", f.ratio_max, "largest D/d");
    c->add_option("--since", f.since, "created at or after (UTC, ISO 8601, e.g. 2026-12-01)");
    c->add_option("--until", f.until, "created before (UTC, ISO 8601)");
    c->add_option("--source", f.source, "bench, simulation, replay, liggghts or import");
    if (with_status_and_excluded) {
        c->add_option("--status", f.status, "recording, complete, aborted, failed or interrupted");
        c->add_flag("--excluded", f.excluded, "only trials excluded from campaigns");
    }
}

pipeline::PictureMaker slice_picture_maker(bool no_pictures) {
    if (no_pictures) return {};
    return [](const pipeline::DemRun& run) { return report::slice_pictures(run); };
}

void warn_no_pictures(const std::string& what, const std::string& error) {
    if (!error.empty()) fmt::print(stderr, "warning: {}: no pictures stored: {}\n", what, error);
}

}  // namespace siloflux::app
