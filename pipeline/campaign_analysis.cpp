#include "pipeline/campaign_analysis.hpp"
#include "pipeline/errors.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <tuple>

#include "db/analyses.hpp"

namespace siloflux::pipeline {

namespace {
nlohmann::json num(double v) {
    return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}
}  // namespace

nlohmann::json CampaignRun::json(ParamNames names) const {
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
                          {"Q_se_basis", analysis::to_string(g.Q_se_basis)},
                          {"Q_se_between_kg_s", num(g.Q_se_between)},
                          {"Q_se_within_kg_s", num(g.Q_se_within)},
                          {"few_trials", g.few_trials},
                          {"Q_ff_kg_s", num(g.Q_ff)},
                          {"F", num(g.F)},
                          {"F_se", num(g.F_se)},
                          {"phi_A", num(g.phi_A)},
                          {"phi_A_se", num(g.phi_A_se)},
                          {"phi_A_velocity_corrected", num(g.phi_A_vel)},
                          {"implausible", g.implausible}});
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
            {"message", campaign_message(r, names)},
            {"needs_phi_ff", r.needs_phi_ff},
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
              {"window",
               select.window ? window_json(*select.window) : nlohmann::json("each trial's own")},
              {"prefer_reparse", select.prefer_reparse},
              {"accept_curved", select.accept_curved}}}};
}

namespace {

// Of each discharge, one trial: see CampaignTrials.
std::vector<db::TrialSummary> one_per_discharge(db::Database& db,
                                                const std::vector<db::TrialSummary>& trials,
                                                bool prefer_reparse,
                                                std::map<std::string, int>& left_out) {
    // The excluded trials of the whole database: a copy of one is left out with it.
    db::TrialFilter ex;
    ex.excluded_only = true;
    std::set<std::string> excluded;
    for (const auto& t : db::list_trials(db, ex)) excluded.insert(t.uid);
    std::map<std::string, std::vector<const db::TrialSummary*>> by_discharge;
    std::vector<std::string> order;  // the discharges in the order of their first trial
    for (const auto& t : trials) {
        if (t.time_scale && std::abs(*t.time_scale - 1.0) > 1e-9) {
            ++left_out["time-compressed copies (replayed faster and recorded again)"];
            continue;
        }
        if (!t.copy_of_uid.empty() && excluded.count(t.copy_of_uid)) {
            ++left_out["copies of an excluded trial"];
            continue;
        }
        auto [it, fresh] = by_discharge.try_emplace(t.discharge_uid());
        if (fresh) order.push_back(t.discharge_uid());
        it->second.push_back(&t);
    }
    std::vector<db::TrialSummary> out;
    for (const auto& key : order) {
        const auto& group = by_discharge[key];
        const db::TrialSummary* pick = nullptr;
        if (prefer_reparse)
            for (const auto* t : group)
                if (t->copy_kind == db::CopyKind::reparse && (!pick || t->id > pick->id)) pick = t;
        if (!pick)
            for (const auto* t : group)
                if (!t->copy_kind) pick = t;  // the original
        if (!pick)
            pick = *std::min_element(group.begin(), group.end(),
                                     [](auto* a, auto* b) { return a->id < b->id; });
        if (group.size() > 1)
            left_out["copies of a discharge counted once (replays, reparses, imports)"] +=
                static_cast<int>(group.size()) - 1;
        out.push_back(*pick);
    }
    return out;
}

}  // namespace

std::string campaign_refusal(const analysis::FluxResult& f, bool accept_curved) {
    if (!f.ok) return "no flux: " + f.message;
    if (f.classification == analysis::FlowClass::no_flow ||
        f.classification == analysis::FlowClass::clogged)
        return to_string(f.classification);
    if (f.stops_in_window > 0)
        return "a stop inside the window (Q of the flowing parts only: not the steady flux)";
    // A flow that ended with no fill known (a clog or an empty silo, the record cannot tell)
    // is taken when its window closed before the end: the flux in it is the steady one.
    if (f.flow_end == analysis::FlowEnd::ended && !f.window_closed_before_end)
        return "ended (the window reaches the end of flow)";
    const bool curved = std::find(f.flags.begin(), f.flags.end(), "curved_window") != f.flags.end();
    if (curved && !accept_curved)
        return fmt::format(
            "curved window (the slope changes by more than {:.0f} % across it: not steady; "
            "--accept-curved takes it)",
            100 * analysis::curvature_flag);
    return {};
}

CampaignTrials take_campaign_trials(db::Database& db, const db::TrialFilter& filter,
                                    const CampaignSelect& select) {
    CampaignTrials out;
    db::TrialFilter f = filter;
    f.include_excluded = false;
    std::vector<db::TrialSummary> complete;
    for (auto& t : db::list_trials(db, f)) {
        if (t.status != db::TrialStatus::complete)
            ++out.left_out[fmt::format("status {}", db::to_string(t.status))];
        else
            complete.push_back(std::move(t));
    }
    for (const auto& t : one_per_discharge(db, complete, select.prefer_reparse, out.left_out)) {
        if (!t.d_mm || !t.D_mm || !t.rho_kg_m3) {
            ++out.left_out["no grain (with its density) or aperture recorded"];
            continue;
        }
        auto a = analyse_trial(db, t, select.window);
        if (auto why = campaign_refusal(a.flux, select.accept_curved); !why.empty()) {
            ++out.left_out[why];
        } else {
            if (a.flux.flow_end == analysis::FlowEnd::ended) ++out.taken_ended;
            if (!a.flux.flags.empty()) ++out.taken_flagged;
            out.taken.push_back(out.considered.size());
        }
        out.considered.push_back(std::move(a));
    }
    return out;
}

CampaignRun analyse_campaign_from_db(db::Database& db, const db::TrialFilter& filter,
                                     const CampaignSelect& select,
                                     const analysis::CampaignConfig& config) {
    CampaignRun run;
    run.select = select;
    run.config = config;
    auto taken = take_campaign_trials(db, filter, select);
    std::vector<analysis::TrialQ> qs;
    for (auto k : taken.taken) {
        const auto& a = taken.considered[k];
        const auto& t = a.trial;
        qs.push_back({t.id, t.grain, *t.d_mm / 1000.0, *t.D_mm / 1000.0, *t.rho_kg_m3,
                      t.phi_cyl.value_or(0.6), a.flux.Q_kg_s, a.flux.Q_se_kg_s});
    }
    run.trials = std::move(taken.considered);
    run.left_out = std::move(taken.left_out);
    run.taken_ended = taken.taken_ended;
    run.taken_flagged = taken.taken_flagged;
    run.result = analysis::analyse_campaign(qs, config);
    return run;
}

Coverage campaign_coverage(db::Database& db, const CampaignSelect& select, int default_repeats) {
    if (default_repeats < 1 || default_repeats > 1000)
        throw BadInput(fmt::format("repeats must be 1 to 1000, not {}", default_repeats));
    Coverage out;
    for (const auto& p : db::list_plan(db))
        out.rows.push_back({p.grain, p.aperture, p.d_mm, p.D_mm, p.repeats, 0, 0, true});
    auto taken = take_campaign_trials(db, {}, select);
    for (auto k : taken.taken) {
        const auto& t = taken.considered[k].trial;
        auto it = std::find_if(out.rows.begin(), out.rows.end(), [&](const CoverageRow& r) {
            return r.grain == t.grain && r.aperture == t.aperture;
        });
        if (it == out.rows.end()) {
            out.rows.push_back(
                {t.grain, t.aperture, *t.d_mm, *t.D_mm, default_repeats, 0, 0, false});
            it = out.rows.end() - 1;
        }
        ++it->good;
    }
    for (auto& r : out.rows) r.missing = std::max(0, r.repeats - r.good);
    std::sort(out.rows.begin(), out.rows.end(), [](const CoverageRow& a, const CoverageRow& b) {
        return std::tie(a.d_mm, a.D_mm, a.grain) < std::tie(b.d_mm, b.D_mm, b.grain);
    });
    out.left_out = std::move(taken.left_out);
    return out;
}

std::int64_t store_campaign(db::Database& db, const CampaignRun& run,
                            const nlohmann::json& filter) {
    auto j = run.json();
    j["filter"] = filter;
    nlohmann::json params = j["params"];
    params["filter"] = filter;
    return db::store_analysis_record(
        db, {0, db::AnalysisScope::campaign, std::nullopt, campaign_method, campaign_method_version,
             params.dump(), j.dump(), ""});
}

std::string campaign_message(const analysis::CampaignResult& r, ParamNames names) {
    if (!r.needs_phi_ff) return r.message;
    return fmt::format(
        "{} (for example {}: the paper's value for its glass beads; give your "
        "grains' own)",
        r.message, names == ParamNames::cli ? "--phi-ff 0.56" : "phi_ff=0.56");
}

std::string campaign_analysis_hint(db::Database& db, const std::string& db_path) {
    for (const bool curved : {false, true}) {
        CampaignSelect select;
        select.accept_curved = curved;
        const auto run = analyse_campaign_from_db(db, {}, select, {});
        const std::string flag = curved ? " --accept-curved" : "";
        const std::string why_curved =
            curved ? "  (its windows are curved, the slope changing by more than 10 % across "
                     "them: a campaign leaves such trials out unless --accept-curved; longer runs "
                     "of more grains are steadier)\n"
                   : "";
        if (run.result.ok)
            return fmt::format("analyse it with: siloflux analyze --db {} --campaign{}\n{}",
                               db_path, flag, why_curved);
        if (run.result.needs_phi_ff)
            return fmt::format(
                "analyse it with: siloflux analyze --db {} --campaign --phi-ff 0.56{}\n"
                "  (it cannot estimate phi_ff itself: {}; 0.56 is the paper's value for its glass "
                "beads: give your grains' own)\n{}",
                db_path, flag, run.result.message, why_curved);
        const bool any_curved =
            std::any_of(run.left_out.begin(), run.left_out.end(),
                        [](const auto& kv) { return kv.first.rfind("curved window", 0) == 0; });
        if (curved || !any_curved)
            return fmt::format("the campaign analysis of {} fails as it stands: {}\n", db_path,
                               run.result.message);
    }
    return {};
}

}  // namespace siloflux::pipeline
