// demo: a simulated trial through the whole path, twice (continuous and poll mode):
// simulated balance on a pseudo-terminal -> serial driver -> SQLite -> analysis.
#include <fmt/format.h>

#include <cmath>
#include <memory>
#include <thread>

#include "apps/acquisition.hpp"
#include "apps/cli.hpp"
#include "apps/trial_analysis.hpp"
#include "daq/pty.hpp"
#include "daq/simulated_balance.hpp"
#include "db/catalog.hpp"
#include "sim/analytic_discharge.hpp"

namespace siloflux::app {

namespace {

struct DemoArgs {
    std::string db = "siloflux-demo.db";
    std::string grain = "glass-1.15", aperture = "D30.0", silo = "pmma-200";
    double duration_s = 10.0, phi_ff = 0.54, n = 13.0;
};

int run_demo(const DemoArgs& a) {
    if (!(a.duration_s >= 5 && a.duration_s <= 600))
        throw UsageError(fmt::format("--duration must be 5 to 600 s, not {}", a.duration_s));
    db::Database database(a.db, db::OpenMode::create);
    db::load_paper_catalog(database);
    auto grain = db::find_grain(database, a.grain);
    auto ap = db::find_aperture(database, a.aperture);
    auto silo = db::find_silo(database, a.silo);

    // The "true" flux: the paper's law Q = A rho_g sqrt(gD) phi_ff (1 - exp(-D/(n d))).
    const double g = 9.81, D = ap.D_mm / 1000.0, d = grain.d_mm / 1000.0;
    const double rho = grain.rho_kg_m3.value_or(2500.0);
    const double A = M_PI * D * D / 4.0;
    const double Q_true = A * rho * std::sqrt(g * D) * a.phi_ff * (1.0 - std::exp(-D / (a.n * d)));
    fmt::print("siloflux demo: {} grains (d = {} mm) through {} (D = {} mm, D/d = {:.1f}) in silo {}\n",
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
        daq::PseudoTerminal pty;
        std::atomic<bool> stop{false};
        std::thread server([&] { daq::serve_pty(pty.master_fd(), balance, stop); });

        AcquireOptions o;
        o.serial.port = pty.slave_path();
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
        o.start.notes = fmt::format("demo, {} mode, true Q = {:.6f} kg/s", daq::to_string(mode), Q_true);
        fmt::print("recording a {:g} s trial in {} mode from the simulated balance on {} ...\n",
                   a.duration_s, daq::to_string(mode), pty.slave_path());
        std::fflush(stdout);
        AcquireResult r;
        try {
            r = run_acquisition(o, interrupted);
        } catch (...) {
            stop.store(true);
            server.join();
            throw;
        }
        stop.store(true);
        server.join();
        if (r.status != "complete") {
            fmt::print(stderr, "trial {} ended {}: {}\n", r.trial_id, r.status, r.reason);
            return exit_failure;
        }
        auto an = analyse_trial(database, std::to_string(r.trial_id), {});
        store_analysis(database, an);
        if (!an.flux.ok) {
            fmt::print(stderr, "trial {}: {}\n", r.trial_id, an.flux.message);
            return exit_failure;
        }
        rows.push_back({daq::to_string(mode), r.trial_id, an.flux.Q_kg_s, an.flux.Q_se_kg_s, r.rate_hz,
                        analysis::to_string(an.flux.rule), r.status, r.samples});
    }
    fmt::print("\n{:>6}  {:<10}  {:>7}  {:>7}  {:<7}  {:>12}  {:>12}  {:>10}  {:>8}\n", "trial", "mode",
               "samples", "rate Hz", "window", "fitted Q", "± se", "true Q", "error");
    bool all_good = true;
    for (const auto& r : rows) {
        double err = (r.Q - Q_true) / Q_true;
        all_good = all_good && std::abs(err) < 0.01;
        fmt::print("{:>6}  {:<10}  {:>7}  {:>7.2f}  {:<7}  {:>8.5f} kg/s  {:>7.5f} kg/s  {:>10.5f}  {:>+7.3f} %\n",
                   r.id, r.mode, r.samples, r.rate, r.rule, r.Q, r.se, Q_true, 100.0 * err);
    }
    fmt::print("\nthe trials are in {}: try `build/bin/siloflux trials list --db {}` and "
               "`build/bin/siloflux analyze --db {} --trial {}`\n",
               a.db, a.db, a.db, rows.front().id);
    if (!all_good) {
        fmt::print(stderr, "a fitted Q is more than 1 % off the simulated one\n");
        return exit_failure;
    }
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
    c->add_option("--grain", a->grain, "grain batch from the paper's catalog")->capture_default_str();
    c->add_option("--aperture", a->aperture, "aperture from the paper's catalog")->capture_default_str();
    c->callback([a, &action] { action = [a] { return run_demo(*a); }; });
}

}  // namespace siloflux::app
