#include "apps/trial_analysis.hpp"

#include <SQLiteCpp/Statement.h>
#include <fmt/format.h>

#include <cmath>

#include "daq/ohaus_protocol.hpp"

namespace siloflux::app {

nlohmann::json TrialAnalysis::json() const {
    const auto& f = flux;
    nlohmann::json clogs = nlohmann::json::array();
    for (const auto& c : f.clogs) clogs.push_back({{"t_s", c.t_s}, {"duration_s", c.duration_s}});
    auto num = [](double v) {
        return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
    };
    return {
        {"trial_id", trial.id},
        {"uid", trial.uid},
        {"status", trial.status},
        {"ok", f.ok},
        {"message", f.message},
        {"classification", f.classification},
        {"Q_kg_s", f.ok ? num(f.Q_kg_s) : nlohmann::json(nullptr)},
        {"Q_se_kg_s", f.ok ? num(f.Q_se_kg_s) : nlohmann::json(nullptr)},
        {"Q_ci95_kg_s", f.ok ? num(f.Q_ci95_kg_s) : nlohmann::json(nullptr)},
        {"dof", num(f.dof)},
        {"rho", num(f.rho)},
        {"flags", f.flags},
        {"se_method", f.se_method},
        {"r2", num(f.r2)},
        {"n", f.n},
        {"window",
         {{"rule", analysis::to_string(f.rule)},
          {"t0_s", num(f.t0_s)},
          {"t1_s", num(f.t1_s)},
          {"m0_kg", num(f.m0_kg)},
          {"m1_kg", num(f.m1_kg)}}},
        {"opening",
         {{"t_s", num(f.t_open_s)}, {"marked", f.opening_marked}, {"m_kg", num(f.m_open_kg)}}},
        {"flow_end_t_s", f.t_end_s ? num(*f.t_end_s) : nlohmann::json(nullptr)},
        {"flow_ended", f.flow_ended},
        {"window_closed_before_end", f.window_closed_before_end},
        {"stops_in_window", f.stops_in_window},
        {"fill_kg", trial.fill_kg ? num(*trial.fill_kg) : nlohmann::json(nullptr)},
        {"discharged_kg", num(f.discharged_kg)},
        {"curvature", num(f.curvature)},
        {"outliers_removed", f.outliers_removed},
        {"clogs", clogs},
        {"method", {{"name", flux_method}, {"version", flux_method_version}}},
        {"params",
         {{"window_kg", {config.m_lo_kg, config.m_hi_kg}},
          {"time_window_s", {config.t_delay_s, config.t_len_s}}}},
    };
}

double sample_grams(double value, const std::string& unit, std::int64_t trial_id,
                    std::int64_t sample) {
    auto g = daq::ohaus::grams_per_unit(unit);
    if (!g)
        throw db::BadInput(fmt::format("trial {}: sample {} has unit '{}', which is not a mass",
                                       trial_id, sample, unit));
    return value * *g;
}

TrialAnalysis analyse_trial(db::Database& db, const std::string& id,
                            const analysis::WindowConfig& cfg) {
    return analyse_trial(db, db::find_trial(db, id), cfg);
}

TrialAnalysis analyse_trial(db::Database& db, const db::TrialSummary& trial,
                            const analysis::WindowConfig& cfg) {
    TrialAnalysis a;
    a.config = cfg;
    a.trial = trial;
    auto s = db::load_samples(db, a.trial.id);
    std::vector<double> m_kg(s.value.size());
    for (std::size_t i = 0; i < s.value.size(); ++i)
        m_kg[i] =
            sample_grams(s.value[i], s.unit(i), a.trial.id, static_cast<std::int64_t>(i)) / 1000.0;
    std::optional<double> mark, supply_end;
    for (const auto& e : db::load_events(db, a.trial.id)) {
        if (e.kind == "aperture_opened" && e.t_s) mark = *e.t_s;
        if (e.kind == "supply_ended" && e.t_s) supply_end = *e.t_s;
    }
    a.flux = analysis::analyse_flux(s.t_s, m_kg, mark, cfg, a.trial.fill_kg, supply_end);
    return a;
}

std::int64_t store_analysis(db::Database& db, const TrialAnalysis& a) {
    auto j = a.json();
    SQLite::Statement st(db.sql(),
                         "INSERT INTO analyses (scope, trial_id, method, version, params_json, "
                         "results_json, created_utc) VALUES ('trial', ?, ?, ?, ?, ?, ?)");
    st.bind(1, a.trial.id);
    st.bind(2, flux_method);
    st.bind(3, flux_method_version);
    st.bind(4, j["params"].dump());
    st.bind(5, j.dump());
    st.bind(6, db::utc_now_iso());
    st.exec();
    return db.sql().getLastInsertRowid();
}

std::int64_t store_dem_record(db::Database& db, std::int64_t trial_id, const nlohmann::json& params,
                              const nlohmann::json& results) {
    SQLite::Statement st(db.sql(),
                         "INSERT INTO analyses (scope, trial_id, method, version, params_json, "
                         "results_json, created_utc) VALUES ('trial', ?, 'dem', '1', ?, ?, ?)");
    st.bind(1, trial_id);
    st.bind(2, params.dump());
    st.bind(3, results.dump());
    st.bind(4, db::utc_now_iso());
    st.exec();
    return db.sql().getLastInsertRowid();
}

void discard_trial(db::Database& db, std::int64_t trial_id) noexcept {
    if (!trial_id) return;
    try {
        db::delete_trial(db, trial_id);
    } catch (...) {
        // The trial stays, marked by its stop record (or as interrupted): nothing is hidden.
    }
}

}  // namespace siloflux::app
