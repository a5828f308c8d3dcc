#include "apps/campaign_analysis.hpp"

#include <SQLiteCpp/Statement.h>
#include <SQLiteCpp/Transaction.h>
#include <fmt/format.h>

#include <cmath>

namespace siloflux::app {

namespace {
nlohmann::json num(double v) {
    return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}
}  // namespace

nlohmann::json CampaignRun::json() const {
    const auto& r = result;
    nlohmann::json groups = nlohmann::json::array();
    for (const auto& g : r.groups)
        groups.push_back({{"grain", g.grain},
                          {"d_mm", g.d_m * 1000},
                          {"D_mm", g.D_m * 1000},
                          {"ratio", g.ratio()},
                          {"n", g.n},
                          {"trial_ids", g.trial_ids},
                          {"Q_mean_kg_s", num(g.Q_mean)},
                          {"Q_sd_kg_s", num(g.Q_sd)},
                          {"Q_se_kg_s", num(g.Q_se)},
                          {"Q_ff_kg_s", num(g.Q_ff)},
                          {"F", num(g.F)},
                          {"F_se", num(g.F_se)},
                          {"phi_A", num(g.phi_A)},
                          {"phi_A_se", num(g.phi_A_se)},
                          {"phi_A_velocity_corrected", num(g.phi_A_vel)}});
    nlohmann::json phi = {
        {"value", num(r.phi_ff.value)}, {"se", num(r.phi_ff.se)}, {"method", r.phi_ff.method}};
    if (r.phi_ff.large_D) {
        const auto& L = *r.phi_ff.large_D;
        phi["large_D"] = {{"groups", L.groups},
                          {"value", num(L.value)},
                          {"rmse", num(L.rmse)},
                          {"se", num(L.se)},
                          {"velocity_corrected", num(L.velocity_corrected)},
                          {"bias_low_by", num(L.bias)},
                          {"bias_corrected", num(L.corrected)},
                          {"bias_corrected_se", num(L.corrected_se)},
                          {"bias_for_n", num(L.bias_n)}};
    }
    if (r.phi_ff.joint) {
        const auto& j = *r.phi_ff.joint;
        phi["joint_fit"] = {
            {"ok", j.ok},    {"phi_ff", num(j.phi_ff)}, {"phi_ff_se", num(j.phi_ff_se)},
            {"n", num(j.n)}, {"n_se", num(j.n_se)},     {"rmse", num(j.rmse)}};
    }
    nlohmann::json laws = nlohmann::json::array();
    for (const auto& f : r.fits) {
        const auto& info = analysis::law_info(f.law);
        nlohmann::json params = nlohmann::json::object();
        for (std::size_t i = 0; i < info.params.size() && i < f.params.size(); ++i)
            params[info.params[i]] = {{"value", num(f.params[i])},
                                      {"se", i < f.se.size() ? num(f.se[i]) : nullptr}};
        nlohmann::json law = {
            {"law", f.name},    {"formula", info.formula}, {"ok", f.ok}, {"message", f.message},
            {"params", params}, {"rmse_F", num(f.rmse)},   {"n", f.n}};
        for (const auto& p : r.published)
            if (p.law == f.law) {
                nlohmann::json pp = nlohmann::json::object();
                for (std::size_t i = 0; i < info.params.size(); ++i)
                    pp[info.params[i]] = p.params[i];
                law["published"] = {{"params", pp}, {"rmse_F", num(p.rmse)}};
            }
        laws.push_back(law);
    }
    return {{"ok", r.ok},
            {"message", r.message},
            {"method", {{"name", campaign_method}, {"version", campaign_method_version}}},
            {"trials_used",
             [&] {
                 int n = 0;
                 for (const auto& g : r.groups) n += g.n;
                 return n;
             }()},
            {"left_out", left_out},
            {"taken_ended", taken_ended},
            {"taken_flagged", taken_flagged},
            {"groups", groups},
            {"phi_ff", phi},
            {"laws", laws},
            {"saturation",
             {{"beverloo_4Cphib_over_pi_phiff", num(r.beverloo_saturation)},
              {"benyamine_Cp_phib_over_phiff", num(r.benyamine_saturation)},
              {"phi_b", num(r.phi_b)}}},
            {"params",
             {{"ratio_threshold", config.ratio_threshold},
              {"phi_ff_given", config.phi_ff_given ? nlohmann::json(*config.phi_ff_given)
                                                   : nlohmann::json(nullptr)},
              {"phi_ff_plain_mean", config.phi_ff_plain_mean},
              {"window_kg", {window.m_lo_kg, window.m_hi_kg}},
              {"time_window_s", {window.t_delay_s, window.t_len_s}}}}};
}

CampaignRun analyse_campaign_from_db(db::Database& db, const db::TrialFilter& filter,
                                     const analysis::WindowConfig& window,
                                     const analysis::CampaignConfig& config) {
    CampaignRun run;
    run.window = window;
    run.config = config;
    db::TrialFilter f = filter;
    f.include_excluded = false;
    std::vector<analysis::TrialQ> qs;
    for (const auto& t : db::list_trials(db, f)) {
        if (t.status != "complete") {
            ++run.left_out[fmt::format("status {}", t.status)];
            continue;
        }
        if (!t.d_mm || !t.D_mm || !t.rho_kg_m3) {
            ++run.left_out["no grain (with its density) or aperture recorded"];
            continue;
        }
        auto a = analyse_trial(db, t, window);
        const auto& c = a.flux.classification;
        // A flow that ended with no fill known (a clog or an empty silo, the record cannot
        // tell) is taken when its window closed before the end: the flux in it is the steady one.
        const bool ended_ok = c == "ended" && a.flux.window_closed_before_end;
        if (!a.flux.ok) {
            ++run.left_out["no flux: " + a.flux.message];
        } else if (c != "steady" && c != "drained" && !ended_ok) {
            ++run.left_out[c == "ended" ? "ended (the window reaches the end of flow)" : c];
        } else {
            if (ended_ok) ++run.taken_ended;
            if (!a.flux.flags.empty()) ++run.taken_flagged;
            qs.push_back({t.id, t.grain, *t.d_mm / 1000.0, *t.D_mm / 1000.0, *t.rho_kg_m3,
                          t.phi_cyl.value_or(0.6), a.flux.Q_kg_s, a.flux.Q_se_kg_s});
        }
        run.trials.push_back(std::move(a));
    }
    run.result = analysis::analyse_campaign(qs, config);
    return run;
}

std::int64_t store_campaign(db::Database& db, const CampaignRun& run,
                            const nlohmann::json& filter) {
    auto j = run.json();
    j["filter"] = filter;
    nlohmann::json params = j["params"];
    params["filter"] = filter;
    SQLite::Statement st(db.sql(),
                         "INSERT INTO analyses (scope, trial_id, method, version, params_json, "
                         "results_json, created_utc) VALUES ('campaign', NULL, ?, ?, ?, ?, ?)");
    st.bind(1, campaign_method);
    st.bind(2, campaign_method_version);
    st.bind(3, params.dump());
    st.bind(4, j.dump());
    st.bind(5, db::utc_now_iso());
    st.exec();
    return db.sql().getLastInsertRowid();
}

}  // namespace siloflux::app
