// demo: a simulated trial through the whole path, twice (continuous and poll mode):
// simulated balance on a pseudo-terminal -> serial driver -> SQLite -> analysis.
#include <fmt/format.h>
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cmath>
#include <memory>
#include <thread>

#include "analysis/flux_laws.hpp"
#include "apps/cli.hpp"
#include "daq/simulated_balance.hpp"
#include "db/catalog.hpp"
#include "pipeline/acquisition.hpp"
#include "pipeline/campaign_analysis.hpp"
#include "pipeline/dem_runner.hpp"
#include "pipeline/sim_campaign.hpp"
#include "pipeline/trial_analysis.hpp"
#include "report/report.hpp"
#include "sim/analytic_discharge.hpp"

namespace siloflux::app {

namespace {

struct DemoArgs {
    std::string db = "siloflux-demo.db", report = "siloflux-demo-report";
    bool no_dem = false;
    int jobs = 0;  // DEM cases at once; 0 = the cores available
    std::string grain = "glass-1.15", aperture = "D30.0", silo = "pmma-200";
    double duration_s = 10.0, phi_ff = 0.54, n = 13.0;
};

// A small DEM campaign through the same pipeline (simulate --campaign's code): d = 2 mm grains
// through three apertures, two seeds each (1000 grains: a bed about 14 mm deep, above the largest
// aperture), every discharge recorded from the simulated balance
// on a pseudo-terminal by the real driver.
int run_dem_campaign(const DemoArgs& a, db::Database& database) {
    pipeline::SimCampaign c;
    c.name = "demo-dem";
    c.base = {{"silo-d", 28.0},
              {"grains", 1000},
              {"discharge-s", 3.0},
              {"balance", {{"drop-height-mm", 50.0}}}};
    c.grains = {{"demo-dem-2.00", 2.0, 0.0, 2500.0, {}}};
    c.apertures_mm = {8.0, 10.0, 12.0};
    c.repeats = 2;
    c.seed = 1;
    c.transport = pipeline::Transport::pty;
    const std::size_t total = c.apertures_mm.size() * static_cast<std::size_t>(c.repeats);
    fmt::print(
        "\nDEM campaign: d = 2 mm grains (1000, recycled) in a 28 mm silo, D/d = 4, 5, 6, two "
        "seeds each "
        "({} cases, {} at a time); each discharge recorded from the simulated balance on a "
        "pseudo-terminal\n",
        total,
        a.jobs > 0 ? a.jobs : static_cast<int>(std::max(1u, std::thread::hardware_concurrency())));
    fmt::print("{:<22}  {:>6}  {:>5}  {:>12}  {:>12}  {:>10}  {:>8}\n", "case", "trial", "D/d",
               "fitted Q", "DEM's own", "difference", "DEM wall");
    std::fflush(stdout);
    pipeline::CampaignRunOptions o;
    o.db = a.db;
    o.command = command_line;
    o.interrupt = &interrupted;
    o.interrupt_reason = interrupt_reason;
    o.jobs = a.jobs;
    // Each case's slices through the axis, stored with its trial for the dashboard.
    o.pictures = slice_picture_maker();
    bool all_ok = true;
    o.on_case = [&](const pipeline::CampaignOutcome& oc) {
        if (oc.state == pipeline::CaseState::done_before) {
            fmt::print("{:<22}  {:>6}  {:>5.1f}  recorded by an earlier demo\n", oc.c.key,
                       oc.result["trial_id"].get<long>(), oc.c.D_mm / 2.0);
        } else if (oc.state == pipeline::CaseState::failed) {
            all_ok = false;
            fmt::print("{:<22}  failed: {}\n", oc.c.key, oc.message);
        } else if (!oc.result["ok"].get<bool>() ||
                   !oc.result["dem_flux_same_interval_kg_s"].is_number()) {
            // Small apertures clog: an arch forms and the flow stops. A result, not a failure.
            const auto& tr = oc.result["trial"];
            fmt::print("{:<22}  {:>6}  {:>5.1f}  {} ({}): left out of F below\n", oc.c.key,
                       oc.result["trial_id"].get<long>(), oc.c.D_mm / 2.0,
                       tr.value("classification", std::string("no flux")),
                       tr.value("message", std::string("")));
        } else {
            double q = oc.result["trial"]["Q_kg_s"].get<double>();
            double own = oc.result["dem_flux_same_interval_kg_s"].get<double>();
            fmt::print(
                "{:<22}  {:>6}  {:>5.1f}  {:>7.5f} kg/s  {:>7.5f} kg/s  {:>+8.2f} %  {:>6.0f} s\n",
                oc.c.key, oc.result["trial_id"].get<long>(), oc.c.D_mm / 2.0, q, own,
                100 * (q / own - 1), oc.result["dem"]["wall_s"].get<double>());
        }
        std::fflush(stdout);
    };
    auto outcomes = pipeline::run_sim_campaign(c, o);
    if (!all_ok || outcomes.size() < total) return exit_failure;
    // The campaign: F vs D/d with the paper's DEM value of phi_ff (no D/d > 50 on one machine).
    analysis::CampaignConfig cc;
    cc.phi_ff_given = 0.56;
    db::TrialFilter f;
    f.grain = c.grains.front().name;
    auto run =
        pipeline::analyse_campaign_from_db(database, f, {}, cc);  // each trial's own (DEM) window
    if (!run.result.ok) {
        fmt::print(stderr, "campaign: {}\n",
                   pipeline::campaign_message(run.result, pipeline::ParamNames::cli));
        return exit_failure;
    }
    fmt::print(
        "\nF = Q / Q_ff with phi_ff = 0.56 (given: the paper's DEM value), mean of the seeds:\n");
    for (const auto& g : run.result.groups)
        fmt::print(
            "  D/d = {:4.1f}  n = {}  F = {:.3f} ± {:.3f}   paper's F = 1 - exp(-D/13d) = {:.3f}\n",
            g.ratio(), g.n, g.F, g.F_se,
            analysis::law_F(analysis::Law::exponential, {13.0}, {g.D_m, g.d_m, g.rho_kg_m3}, 0));
    const auto& e = run.result.fits.front();
    if (e.ok)
        fmt::print(
            "fitted n = {:.1f} ± {:.1f} (the paper: 13 from experiments; its simulations approach "
            "free fall "
            "more slowly)\n",
            e.params[0], e.se[0]);
    pipeline::store_campaign(database, run, {{"grain", c.grains.front().name}});
    auto files = report::write_report(database, run, a.report, true);
    fmt::print("wrote {} figure and table files to {}/\n", files.written.size(), a.report);
    return exit_ok;
}

int run_demo(const DemoArgs& a) {
    if (!(a.duration_s >= 5 && a.duration_s <= 600))
        throw UsageError(fmt::format("--duration must be 5 to 600 s, not {}", a.duration_s));
    if (a.jobs < 0)
        throw UsageError(
            fmt::format("--jobs must be >= 0 (0: the cores available), not {}", a.jobs));
    db::Database database(a.db, db::OpenMode::create);
    db::load_paper_catalog(database);
    auto grain = db::find_grain(database, a.grain);
    auto ap = db::find_aperture(database, a.aperture);
    auto silo = db::find_silo(database, a.silo);

    // The "true" flux: the paper's law Q = Q_ff F, F = 1 - exp(-D/(n d)), with analysis/'s own
    // Q_ff and F (and their g).
    analysis::FluxPoint pt;
    pt.D_m = ap.D_mm / 1000.0;
    pt.d_m = grain.d_mm / 1000.0;
    pt.rho_kg_m3 = grain.rho_kg_m3.value_or(2500.0);
    const double Q_true = analysis::free_fall_flux_kg_s(pt.D_m, pt.rho_kg_m3, a.phi_ff) *
                          analysis::law_F(analysis::Law::exponential, {a.n}, pt, a.phi_ff);
    fmt::print(
        "siloflux demo: {} grains (d = {} mm) through {} (D = {} mm, D/d = {:.1f}) in silo {}\n",
        grain.name, grain.d_mm, ap.name, ap.D_mm, ap.D_mm / grain.d_mm, silo.name);
    fmt::print("simulated flux from F = 1 - exp(-D/{}d), phi_ff = {}: Q = {:.4f} kg/s\n\n", a.n,
               a.phi_ff, Q_true);

    install_signal_handlers();
    struct Row {
        std::string mode;
        std::int64_t id;
        double Q, se, rate;
        std::string rule, status;
        std::int64_t samples;
    };
    std::vector<Row> rows;
    int seed = 1;
    for (auto mode : {daq::AcquisitionMode::continuous, daq::AcquisitionMode::poll}) {
        sim::AnalyticDischarge model;
        model.flux_g_s = Q_true * 1000.0;
        model.open_at_s = 1.5;
        model.fill_g = 5000.0;
        daq::SimulatedBalanceConfig cfg;
        cfg.seed = static_cast<std::uint64_t>(seed++);
        daq::SimulatedBalance balance([model](double t) { return model.mass_g(t); }, cfg);
        pipeline::AcquireOptions o;
        o.interrupt_reason = interrupt_reason;
        o.balance.mode = mode;
        o.duration_s = a.duration_s;
        o.db_path = a.db;
        o.interactive = false;
        o.live_line = true;
        o.start.grain_id = grain.id;
        o.start.aperture_id = ap.id;
        o.start.silo_id = silo.id;
        o.start.fill_kg = model.fill_g / 1000.0;
        o.start.operator_name = "demo";
        o.start.command = command_line;
        o.start.notes =
            fmt::format("demo, {} mode, true Q = {:.6f} kg/s", daq::to_string(mode), Q_true);
        fmt::print(
            "recording a {:g} s trial in {} mode from the simulated balance on a pseudo-terminal "
            "...\n",
            a.duration_s, daq::to_string(mode));
        std::fflush(stdout);
        pipeline::AcquireResult r = pipeline::acquire_from_simulated(balance, o, interrupted);
        if (r.status != db::TrialStatus::complete) {
            fmt::print(stderr, "trial {} ended {}: {}\n", r.trial_id, db::to_string(r.status),
                       r.reason);
            return exit_failure;
        }
        auto an = pipeline::analyse_trial(database, std::to_string(r.trial_id), {});
        pipeline::store_analysis(database, an);
        if (!an.flux.ok) {
            fmt::print(stderr, "trial {}: {}\n", r.trial_id, an.flux.message);
            return exit_failure;
        }
        rows.push_back({daq::to_string(mode), r.trial_id, an.flux.Q_kg_s, an.flux.Q_se_kg_s,
                        r.rate_hz, analysis::to_string(an.flux.rule), db::to_string(r.status),
                        r.samples});
    }
    fmt::print("\n{:>6}  {:<10}  {:>7}  {:>7}  {:<7}  {:>12}  {:>12}  {:>10}  {:>8}\n", "trial",
               "mode", "samples", "rate Hz", "window", "fitted Q", "± se", "true Q", "error");
    bool all_good = true;
    for (const auto& r : rows) {
        double err = (r.Q - Q_true) / Q_true;
        all_good = all_good && std::abs(err) < 0.01;
        fmt::print(
            "{:>6}  {:<10}  {:>7}  {:>7.2f}  {:<7}  {:>8.5f} kg/s  {:>7.5f} kg/s  {:>10.5f}  "
            "{:>+7.3f} %\n",
            r.id, r.mode, r.samples, r.rate, r.rule, r.Q, r.se, Q_true, 100.0 * err);
    }
    if (!all_good) {
        fmt::print(stderr, "a fitted Q is more than 1 % off the simulated one\n");
        return exit_failure;
    }
    if (!a.no_dem && run_dem_campaign(a, database) != exit_ok) return exit_failure;
    // Commands that work on what was recorded: a campaign's analysis needs the DEM campaign's
    // groups (two analytic trials of one aperture give no phi_ff).
    fmt::print(
        "\nthe trials are in {}: try `build/bin/siloflux trials list --db {}` and "
        "`build/bin/siloflux analyze --db {} {}`; `build/bin/siloflux serve --db {}` "
        "shows them in a browser{}\n",
        a.db, a.db, a.db, a.no_dem ? fmt::format("--trial {}", rows.front().id) : "--campaign",
        a.db, a.no_dem ? "" : " (a DEM trial's page with its pictures of the grains)");
    return exit_ok;
}

}  // namespace

void register_demo_command(CLI::App& app, Action& action) {
    auto a = std::make_shared<DemoArgs>();
    auto* c = app.add_subcommand("demo",
                                 "record two simulated trials through the whole pipeline (pseudo-"
                                 "terminal, driver, database, analysis) and compare the fitted Q "
                                 "with the simulated one");
    c->add_option("--db", a->db, "database to record into")->capture_default_str();
    c->add_option("--duration", a->duration_s, "seconds per trial")->capture_default_str();
    c->add_option("--grain", a->grain, "grain batch from the paper's catalog")
        ->capture_default_str();
    c->add_option("--aperture", a->aperture, "aperture from the paper's catalog")
        ->capture_default_str();
    c->add_option("--report", a->report, "folder for the DEM campaign's figures")
        ->capture_default_str();
    c->add_option("--jobs", a->jobs, "DEM cases at once (0: the cores available)")
        ->capture_default_str();
    c->add_flag("--no-dem", a->no_dem, "skip the DEM campaign (the analytic trials only)");
    c->callback([a, &action] { action = [a] { return run_demo(*a); }; });
}

}  // namespace siloflux::app
