// report: the campaign's figures and parameter tables.
#include <fmt/format.h>

#include <memory>

#include "apps/campaign_analysis.hpp"
#include "apps/cli.hpp"
#include "apps/filter_args.hpp"
#include "apps/report.hpp"

namespace siloflux::app {

namespace {

struct ReportArgs {
    std::string db, out, window_kg = "0.5,2", time_window = "1,30";
    FilterArgs filter;
    std::optional<double> phi_ff;
    double threshold = 50;
    bool no_trials = false;
};

int run_report(const ReportArgs& a) {
    if (a.out.empty()) throw UsageError("--out DIR is required");
    analysis::WindowConfig w;
    std::tie(w.m_lo_kg, w.m_hi_kg) = parse_pair(a.window_kg, "--window-kg");
    std::tie(w.t_delay_s, w.t_len_s) = parse_pair(a.time_window, "--time-window");
    analysis::CampaignConfig cc;
    cc.phi_ff_given = a.phi_ff;
    cc.ratio_threshold = a.threshold;
    try {
        w.validate();
        cc.validate();
    } catch (const std::invalid_argument& e) {
        throw UsageError(e.what());
    }
    auto f = a.filter.filter();
    db::Database d(a.db, db::OpenMode::existing);
    auto run = analyse_campaign_from_db(d, f, w, cc);
    auto files = write_report(d, run, a.out, !a.no_trials);
    for (const auto& p : files.written) fmt::print("{}\n", p);
    if (!run.result.ok) {
        fmt::print(stderr, "campaign figures not written: {}\n", run.result.message);
        return exit_failure;
    }
    fmt::print(stderr, "wrote {} files to {} (phi_ff = {:.4f}, {})\n", files.written.size(), a.out,
               run.result.phi_ff.value, run.result.phi_ff.method);
    return exit_ok;
}

}  // namespace

void register_report_command(CLI::App& app, Action& action) {
    auto a = std::make_shared<ReportArgs>();
    auto* c = app.add_subcommand("report",
                                 "write the campaign's figures (PNG and SVG: M(t) per trial, Q vs D, "
                                 "<phi>_A vs D/d, F vs D/d with the laws) and its parameter tables");
    add_db_option(c, a->db);
    c->add_option("--out,-o", a->out, "folder to write into")->required();
    a->filter.add(c, false);
    c->add_option("--phi-ff", a->phi_ff, "use this free-fall packing instead of estimating it");
    c->add_option("--threshold", a->threshold, "phi_ff from the groups with D/d above this")->capture_default_str();
    c->add_option("--window-kg", a->window_kg, "mass window of each trial, kg")->capture_default_str();
    c->add_option("--time-window", a->time_window, "time window for small fluxes: delay,length in s")
        ->capture_default_str();
    c->add_flag("--no-trials", a->no_trials, "no per-trial M(t) figures");
    c->callback([a, &action] { action = [a] { return run_report(*a); }; });
}

}  // namespace siloflux::app
