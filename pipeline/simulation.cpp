#include "pipeline/simulation.hpp"

#include <fmt/format.h>

#include <cmath>
#include <filesystem>

#include "core/range.hpp"
#include "daq/simulated_balance.hpp"
#include "db/catalog.hpp"
#include "db/pictures.hpp"
#include "pipeline/acquisition.hpp"
#include "pipeline/errors.hpp"
#include "pipeline/trial_analysis.hpp"
#include "sim/balance_model.hpp"

namespace siloflux::pipeline {

const char* to_string(Transport t) { return t == Transport::pty ? "pty" : "memory"; }

std::optional<Transport> parse_transport(std::string_view s) {
    for (auto t : {Transport::pty, Transport::memory})
        if (s == to_string(t)) return t;
    return std::nullopt;
}

void SimulateArgs::balance_from_json(const nlohmann::json& b, const std::string& where) {
    if (!b.is_object()) throw BadInput(fmt::format("{}: \"balance\" must be an object", where));
    for (const auto& [k, v] : b.items()) {
        double* field = k == "drop-height-mm" ? &drop_height_mm
                        : k == "filter-tau-s" ? &filter_tau_s
                        : k == "open-at-s"    ? &open_at_s
                        : k == "noise-g"      ? &noise_g
                                              : nullptr;
        if (!field)
            throw BadInput(fmt::format(
                "{}: unknown balance key '{}' (drop-height-mm, filter-tau-s, open-at-s, noise-g)",
                where, k));
        if (!v.is_number())
            throw BadInput(
                fmt::format("{}: balance.{} must be a number, not {}", where, k, v.dump()));
        *field = v.get<double>();
    }
}

namespace {

sim::BalanceModelConfig balance_model(const SimulateArgs& a, const sim::dem::SiloConfig& cfg) {
    sim::BalanceModelConfig bm;
    bm.drop_height_m = a.drop_height_mm / 1000;
    bm.filter_tau_s = a.filter_tau_s;
    bm.open_at_s = a.open_at_s;
    bm.exit_velocity_m_s = std::sqrt(9.81 * cfg.D_m);
    return bm;
}

}  // namespace

void names_from_scenario(const nlohmann::json& scenario, const std::string& where,
                         std::string& grain, std::string& aperture, std::string& silo) {
    if (!scenario.is_object()) return;
    for (auto [key, name] : {std::pair<const char*, std::string*>{"grain", &grain},
                             {"aperture", &aperture},
                             {"silo", &silo}}) {
        if (!scenario.contains(key)) continue;
        if (!scenario[key].is_string())
            throw BadInput(fmt::format("{}: '{}' must be a catalog name, not {}", where, key,
                                       scenario[key].dump()));
        if (name->empty()) *name = scenario[key].get<std::string>();
    }
}

void resolve_run_catalog(const std::string& db_path, const DemArgs& run, const std::string& grain,
                         const std::string& aperture, const std::string& silo,
                         db::TrialStart& start) {
    if (grain.empty() && aperture.empty() && silo.empty()) return;
    std::error_code ec;
    if (!std::filesystem::exists(db_path, ec))
        throw BadInput(fmt::format(
            "{} does not exist, so its catalog has no grain, aperture or silo yet", db_path));
    db::Database d(db_path, db::OpenMode::existing);
    if (!grain.empty()) {
        auto g = db::find_grain(d, grain);
        if (std::abs(g.d_mm - run.d_mm) > 1e-9)
            throw BadInput(fmt::format("grain {} has d = {} mm but the run's d is {} mm", g.name,
                                       g.d_mm, run.d_mm));
        start.grain_id = g.id;
    }
    if (!aperture.empty()) {
        auto ap = db::find_aperture(d, aperture);
        if (std::abs(ap.D_mm - run.D_mm) > 1e-9)
            throw BadInput(fmt::format("aperture {} has D = {} mm but the run's D is {} mm",
                                       ap.name, ap.D_mm, run.D_mm));
        start.aperture_id = ap.id;
    }
    if (!silo.empty()) start.silo_id = db::find_silo(d, silo).id;
}

PreparedTrial prepare_simulated_trial(const SimulateArgs& a) {
    PreparedTrial p;
    p.args = a;
    auto cfg = a.dem.config();  // validated
    auto bm = balance_model(a, cfg);
    try {
        bm.validate();
    } catch (const std::invalid_argument& e) {
        throw BadInput(e.what());
    }
    Range::below(0, 100, "g").require<BadInput>("noise", a.noise_g);
    // Catalog references, checked before anything runs.
    db::TrialStart& start = p.start;
    resolve_run_catalog(a.db, a.dem, a.grain, a.aperture, a.silo, start);
    start.source = db::TrialSource::simulation;
    start.seed = static_cast<std::int64_t>(a.dem.seed);
    nlohmann::json scenario = a.dem.to_json();
    scenario["model"] = "dem";
    scenario["balance"] = {{"drop-height-mm", a.drop_height_mm},
                           {"filter-tau-s", a.filter_tau_s},
                           {"open-at-s", a.open_at_s},
                           {"noise-g", a.noise_g}};
    scenario["transport"] = to_string(a.transport);
    // The window this trial is analysed with by default (the DEM's, S.III), kept with it.
    scenario["analysis_window"] = window_json(dem_window(a.dem.discharge_s, 10.0));
    for (const auto& [k, v] : a.extra_scenario.items()) scenario[k] = v;
    p.scenario = scenario;
    start.scenario_json = scenario.dump();
    start.drop_height_mm = a.drop_height_mm;
    start.command = a.command;
    start.notes =
        fmt::format("DEM: {} grains, d = {} mm, D = {} mm", cfg.grains, a.dem.d_mm, a.dem.D_mm);
    return p;
}

StoredPictures store_run_pictures(db::Database& d, std::int64_t trial_id, const DemRun& run,
                                  const PictureMaker& pictures) {
    StoredPictures out;
    if (!pictures || run.slices.empty()) return out;
    try {
        auto made = pictures(run);
        db::store_trial_pictures(d, trial_id, made);
        for (const auto& p : made) out.names.push_back(p.name);
    } catch (const std::exception& e) {
        out.error = e.what();
    }
    return out;
}

nlohmann::json record_simulated_trial(const PreparedTrial& p, const DemRun& run,
                                      const std::atomic<bool>& interrupt,
                                      const PictureMaker& pictures) {
    const SimulateArgs& a = p.args;
    auto bm = balance_model(a, run.config);
    std::vector<double> t, m;
    for (const auto& s : run.samples) t.push_back(s.t_s), m.push_back(s.mass_out_kg);
    auto signal = sim::balance_signal(t, m, bm);

    // The same path as the bench: the simulated balance, the driver, the recorder.
    daq::SimulatedBalanceConfig bc;
    bc.seed = a.dem.seed;
    bc.noise_g = a.noise_g;
    daq::SimulatedBalance balance([&signal](double tb) { return signal.at(tb); }, bc);
    AcquireOptions o;
    o.balance.mode = daq::AcquisitionMode::continuous;
    // Until the filter has settled after the last grain; ending halfway between two readings,
    // so that both transports keep the same number of lines.
    double want = a.open_at_s + bm.fall_time_s() + a.dem.discharge_s + 5 * a.filter_tau_s + 1.0;
    // The slots are at (k + phase) / rate; the end at (k + phase + 1/2) / rate, the first such
    // point after `want`.
    o.duration_s = (std::ceil(want * bc.rate_hz - bc.phase - 0.5) + bc.phase + 0.5) / bc.rate_hz;
    o.db_path = a.db;
    o.interactive = false;
    o.live_line = !a.quiet && a.transport == Transport::pty;
    o.start = p.start;
    o.interrupt_reason = a.interrupt_reason;
    // What the trial knows of its source: the grains in the silo, and when the DEM's discharge
    // ended on the balance's clock (opening, fall, the run's discharge time).
    o.start.fill_kg = run.fill_kg;
    const double supply_end = a.open_at_s + bm.fall_time_s() + a.dem.discharge_s;
    o.source_events.push_back(
        {supply_end, "supply_ended",
         fmt::format("the simulated discharge ended: the DEM ran {:g} s after the opening",
                     a.dem.discharge_s)});
    std::string port = "memory";
    AcquireResult r = a.transport == Transport::pty
                          ? acquire_from_simulated(balance, o, interrupt, &port)
                          : acquire_from_memory(balance, o, interrupt);
    nlohmann::json out = {{"trial_id", r.trial_id},
                          {"uid", r.uid},
                          {"samples", r.samples},
                          {"db", a.db},
                          {"status", db::to_string(r.status)},
                          {"reason", r.reason},
                          {"transport", to_string(a.transport)},
                          {"port", port},
                          {"ok", false}};
    out["dem"] = run.json;
    if (r.status != db::TrialStatus::complete) return out;

    // The recorded trial analysed with the DEM's window kind, beside the DEM's own flux over the
    // same interval (the balance's clock mapped back: opening, fall, and the filter's lag).
    db::Database d(a.db, db::OpenMode::existing);
    auto w = dem_window(a.dem.discharge_s, 10.0);
    auto an = analyse_trial(d, std::to_string(r.trial_id), w);
    store_analysis(d, an);
    out["trial"] = an.json();
    out["ok"] = an.flux.ok;
    std::optional<double> dem_same;
    if (an.flux.ok) {
        double shift = a.open_at_s + bm.fall_time_s() + a.filter_tau_s;
        std::size_t i0 = 0, i1 = 0;
        while (i0 < t.size() && t[i0] < an.flux.t0_s - shift) ++i0;
        i1 = i0;
        while (i1 < t.size() && t[i1] <= an.flux.t1_s - shift) ++i1;
        auto fl = analysis::fit_line(t, m, i0, i1);
        if (fl.n >= 3) dem_same = fl.slope;
    }
    out["dem_flux_same_interval_kg_s"] =
        dem_same ? nlohmann::json(*dem_same) : nlohmann::json(nullptr);
    // Pictures of the grains for the dashboard, before the DEM's record: that record marks a
    // campaign's case done, so a run killed in between records the case again, pictures and all.
    const auto stored = store_run_pictures(d, r.trial_id, run, pictures);
    out["pictures"] = stored.names;
    if (!stored.error.empty()) out["pictures_error"] = stored.error;
    // The DEM's own results (its Q, the aperture fields), stored with the trial.
    nlohmann::json res = run.json;
    res["dem_flux_same_interval_kg_s"] = out["dem_flux_same_interval_kg_s"];
    store_dem_record(d, r.trial_id, p.scenario, res);
    return out;
}

}  // namespace siloflux::pipeline
