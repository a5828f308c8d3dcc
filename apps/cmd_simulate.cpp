// simulate: a DEM discharge behind a simulated balance, recorded through the same path as a
// bench trial: balance model -> simulated balance on a pseudo-terminal -> serial driver ->
// database -> analysis.
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <SQLiteCpp/Statement.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>

#include "apps/acquisition.hpp"
#include "apps/cli.hpp"
#include "apps/dem_runner.hpp"
#include "apps/trial_analysis.hpp"
#include "daq/simulated_balance.hpp"
#include "db/catalog.hpp"
#include "sim/balance_model.hpp"

namespace siloflux::app {

namespace {

struct SimulateArgs {
    DemArgs dem;
    std::string scenario, db, grain, aperture, silo;
    double drop_height_mm = 300, filter_tau_s = 0.15, open_at_s = 2.0, noise_g = 0.01;
    bool json = false, quiet = false;
};

nlohmann::json read_scenario(const std::string& path) {
    std::ifstream f(path);
    if (!f) throw UsageError(fmt::format("cannot read the scenario {}", path));
    try {
        return nlohmann::json::parse(f);
    } catch (const nlohmann::json::parse_error& e) {
        throw UsageError(fmt::format("{} is not valid JSON: {}", path, e.what()));
    }
}

int simulate_trial_impl(SimulateArgs a, nlohmann::json* result);

int run_simulate(SimulateArgs a, CLI::App* cmd) {
    // A scenario file gives the defaults; flags given on the command line win.
    if (!a.scenario.empty()) {
        auto j = read_scenario(a.scenario);
        DemArgs from_file = a.dem;
        from_file.from_json(j, a.scenario);
        // Re-apply the flags the user gave.
        auto given = [&](const char* flag) { return cmd->count(flag) > 0; };
        DemArgs merged = from_file;
        if (given("--d")) merged.d_mm = a.dem.d_mm;
        if (given("--D")) merged.D_mm = a.dem.D_mm;
        if (given("--silo-d")) merged.silo_d_mm = a.dem.silo_d_mm;
        if (given("--grains")) merged.grains = a.dem.grains;
        if (given("--discharge-s")) merged.discharge_s = a.dem.discharge_s;
        if (given("--seed")) merged.seed = a.dem.seed;
        if (given("--threads")) merged.threads = a.dem.threads;
        a.dem = merged;
        if (j.contains("balance")) {
            const auto& b = j["balance"];
            auto num = [&](const char* k, double& v) {
                if (!b.contains(k)) return;
                if (!b[k].is_number()) throw UsageError(fmt::format("{}: balance.{} must be a number", a.scenario, k));
                v = b[k].get<double>();
            };
            num("drop-height-mm", a.drop_height_mm);
            num("filter-tau-s", a.filter_tau_s);
            num("open-at-s", a.open_at_s);
            num("noise-g", a.noise_g);
        }
        for (const char* k : {"grain", "aperture", "silo"})
            if (j.contains(k) && j[k].is_string() && !given((std::string("--") + k).c_str()))
                (k[0] == 'g' ? a.grain : k[0] == 'a' ? a.aperture : a.silo) = j[k].get<std::string>();
    }
    return simulate_trial_impl(std::move(a), nullptr);
}

int simulate_trial_impl(SimulateArgs a, nlohmann::json* result) {
    auto cfg = a.dem.config();  // validated
    sim::BalanceModelConfig bm;
    bm.drop_height_m = a.drop_height_mm / 1000;
    bm.filter_tau_s = a.filter_tau_s;
    bm.open_at_s = a.open_at_s;
    bm.exit_velocity_m_s = std::sqrt(9.81 * cfg.D_m);
    try {
        bm.validate();
    } catch (const std::invalid_argument& e) {
        throw UsageError(e.what());
    }
    if (!(a.noise_g >= 0 && a.noise_g < 100)) throw UsageError(fmt::format("noise must be 0 to 100 g, not {}", a.noise_g));
    // Catalog references, checked before anything runs.
    db::TrialStart start;
    {
        std::error_code ec;
        if ((!a.grain.empty() || !a.aperture.empty() || !a.silo.empty()) && !std::filesystem::exists(a.db, ec))
            throw UsageError(fmt::format("{} does not exist, so its catalog has no grain, aperture or silo yet", a.db));
        if (!a.grain.empty() || !a.aperture.empty() || !a.silo.empty()) {
            db::Database d(a.db, db::OpenMode::existing);
            if (!a.grain.empty()) {
                auto g = db::find_grain(d, a.grain);
                if (std::abs(g.d_mm - a.dem.d_mm) > 1e-9)
                    throw UsageError(fmt::format("grain {} has d = {} mm but the simulation uses --d {}", g.name, g.d_mm, a.dem.d_mm));
                start.grain_id = g.id;
            }
            if (!a.aperture.empty()) {
                auto ap = db::find_aperture(d, a.aperture);
                if (std::abs(ap.D_mm - a.dem.D_mm) > 1e-9)
                    throw UsageError(fmt::format("aperture {} has D = {} mm but the simulation uses --D {}", ap.name, ap.D_mm, a.dem.D_mm));
                start.aperture_id = ap.id;
            }
            if (!a.silo.empty()) start.silo_id = db::find_silo(d, a.silo).id;
        }
    }

    install_signal_handlers();
    if (!a.quiet) fmt::print(stderr, "simulating {} grains through D = {} mm ...\n", cfg.grains, a.dem.D_mm);
    auto run = run_dem(a.dem, !a.quiet);
    std::vector<double> t, m;
    for (const auto& s : run.samples) t.push_back(s.t_s), m.push_back(s.mass_out_kg);
    auto signal = sim::balance_signal(t, m, bm);

    // The same path as the bench: the simulated balance on a pseudo-terminal, the driver.
    daq::SimulatedBalanceConfig bc;
    bc.seed = a.dem.seed;
    bc.noise_g = a.noise_g;
    daq::SimulatedBalance balance([&signal](double tb) { return signal.at(tb); }, bc);
    AcquireOptions o;
    o.balance.mode = daq::AcquisitionMode::continuous;
    o.duration_s = a.open_at_s + bm.fall_time_s() + a.dem.discharge_s + 5 * a.filter_tau_s + 1.0;
    o.db_path = a.db;
    o.interactive = false;
    o.live_line = !a.quiet;
    start.source = "simulation";
    start.seed = static_cast<std::int64_t>(a.dem.seed);
    nlohmann::json scenario = a.dem.to_json();
    scenario["model"] = "dem";
    scenario["balance"] = {{"drop-height-mm", a.drop_height_mm}, {"filter-tau-s", a.filter_tau_s},
                           {"open-at-s", a.open_at_s}, {"noise-g", a.noise_g}};
    start.scenario_json = scenario.dump();
    start.drop_height_mm = a.drop_height_mm;
    start.command = command_line;
    start.notes = fmt::format("DEM: {} grains, d = {} mm, D = {} mm", cfg.grains, a.dem.d_mm, a.dem.D_mm);
    o.start = start;
    std::string port;
    AcquireResult r = acquire_from_simulated(balance, o, interrupted, &port);
    if (r.status != "complete") {
        fmt::print(stderr, "trial {} ended {}: {}\n", r.trial_id, r.status, r.reason);
        return exit_failure;
    }

    // The recorded trial analysed with the DEM's window kind, beside the DEM's own flux over the
    // same interval (the balance's clock mapped back: opening, fall, and the filter's lag).
    db::Database d(a.db, db::OpenMode::existing);
    auto w = dem_window(a.dem.discharge_s, 10.0);
    auto an = analyse_trial(d, std::to_string(r.trial_id), w);
    store_analysis(d, an);
    nlohmann::json out = {{"trial_id", r.trial_id}, {"uid", r.uid}, {"samples", r.samples}, {"db", a.db}};
    out["trial"] = an.json();
    out["dem"] = run.json;
    std::optional<double> dem_same;
    if (an.flux.ok) {
        // The opening on the balance's clock is at open_at + fall; the filter lags a ramp by tau.
        double shift = a.open_at_s + bm.fall_time_s() + a.filter_tau_s;
        std::size_t i0 = 0, i1 = 0;
        while (i0 < t.size() && t[i0] < an.flux.t0_s - shift) ++i0;
        i1 = i0;
        while (i1 < t.size() && t[i1] <= an.flux.t1_s - shift) ++i1;
        auto fl = analysis::fit_line(t, m, i0, i1);
        if (fl.n >= 3) dem_same = fl.slope;
    }
    out["dem_flux_same_interval_kg_s"] = dem_same ? nlohmann::json(*dem_same) : nlohmann::json(nullptr);
    {
        // The DEM's own results, stored with the trial.
        SQLite::Statement st(d.sql(), "INSERT INTO analyses (scope, trial_id, method, version, params_json, "
                                      "results_json, created_utc) VALUES ('trial', ?, 'dem', '1', ?, ?, ?)");
        st.bind(1, r.trial_id);
        st.bind(2, scenario.dump());
        nlohmann::json res = run.json;
        res["dem_flux_same_interval_kg_s"] = out["dem_flux_same_interval_kg_s"];
        st.bind(3, res.dump());
        st.bind(4, db::utc_now_iso());
        st.exec();
    }
    if (result) {
        *result = out;
    } else if (a.json) {
        fmt::print("{}\n", out.dump(2));
    } else {
        fmt::print("trial {} recorded through {} ({} samples)\n", r.trial_id, port, r.samples);
        if (an.flux.ok && dem_same)
            fmt::print("analysed Q = {:.5f} ± {:.5f} kg/s ({} window); the DEM's own flux over the same interval "
                       "{:.5f} kg/s ({:+.2f} %); the DEM's Q over its own window {:.5f} kg/s\n",
                       an.flux.Q_kg_s, an.flux.Q_se_kg_s, analysis::to_string(an.flux.rule), *dem_same,
                       100 * (an.flux.Q_kg_s / *dem_same - 1), run.q.Q_kg_s);
        else
            fmt::print("no flux: {}\n", an.flux.message);
    }
    return an.flux.ok ? exit_ok : exit_failure;
}

}  // namespace

nlohmann::json simulate_dem_trial(const DemArgs& dem, const std::string& db_path, const std::string& grain,
                                  const std::string& aperture, const std::string& silo, bool quiet) {
    SimulateArgs a;
    a.dem = dem;
    a.db = db_path;
    a.grain = grain;
    a.aperture = aperture;
    a.silo = silo;
    a.quiet = quiet;
    a.drop_height_mm = 50;
    nlohmann::json out;
    if (simulate_trial_impl(a, &out) != exit_ok && out.is_null())
        throw std::runtime_error("the simulated trial did not complete");
    return out;
}

void register_simulate_command(CLI::App& app, Action& action) {
    auto a = std::make_shared<SimulateArgs>();
    auto* c = app.add_subcommand(
        "simulate",
        "run the DEM, then record its discharge from a simulated balance on a pseudo-terminal through the "
        "real driver into the database, and analyse it");
    c->add_option("--scenario", a->scenario, "JSON file whose keys are the `dem run` flags (and a \"balance\" object)");
    a->dem.add_options(c);
    add_db_option(c, a->db);
    c->add_option("--grain", a->grain, "catalog grain for the trial (its d must match --d)");
    c->add_option("--aperture", a->aperture, "catalog aperture for the trial (its D must match --D)");
    c->add_option("--silo", a->silo, "catalog silo for the trial");
    c->add_option("--drop-height-mm", a->drop_height_mm, "balance model: fall from the aperture to the container")
        ->capture_default_str();
    c->add_option("--filter-tau", a->filter_tau_s, "balance model: filter time constant, s")->capture_default_str();
    c->add_option("--open-at", a->open_at_s, "balance model: seconds of recording before the opening")
        ->capture_default_str();
    c->add_option("--noise-g", a->noise_g, "balance: reading noise, g")->capture_default_str();
    c->add_flag("--json", a->json, "print JSON");
    c->add_flag("--quiet", a->quiet, "no progress output");
    c->callback([a, c, &action] { action = [a, c] { return run_simulate(*a, c); }; });
}

}  // namespace siloflux::app
