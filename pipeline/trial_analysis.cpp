#include "pipeline/trial_analysis.hpp"
#include "pipeline/errors.hpp"

#include <fmt/format.h>

#include <cmath>
#include <tuple>

#include "daq/ohaus_protocol.hpp"
#include "db/analyses.hpp"

namespace siloflux::pipeline {

nlohmann::json TrialAnalysis::json() const {
    const auto& f = flux;
    nlohmann::json clogs = nlohmann::json::array();
    for (const auto& c : f.clogs) clogs.push_back({{"t_s", c.t_s}, {"duration_s", c.duration_s}});
    auto num = [](double v) {
        return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
    };
    // A flow that never started has no Q (not Q = 0 ± 0): its class says what it was.
    const bool has_q = f.ok && f.classification != analysis::FlowClass::no_flow;
    return {
        {"trial_id", trial.id},
        {"uid", trial.uid},
        {"status", trial.status},
        {"ok", f.ok},
        {"message", f.message},
        {"classification", analysis::to_string(f.classification)},
        {"Q_kg_s", has_q ? num(f.Q_kg_s) : nlohmann::json(nullptr)},
        {"Q_se_kg_s", has_q ? num(f.Q_se_kg_s) : nlohmann::json(nullptr)},
        {"Q_ci95_kg_s", has_q ? num(f.Q_ci95_kg_s) : nlohmann::json(nullptr)},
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
          {"m1_kg", num(f.m1_kg)},
          {"gaps",
           [&] {
               nlohmann::json g = nlohmann::json::array();
               for (const auto& [a, b] : f.window_gaps) g.push_back({a, b});
               return g;
           }()}}},
        {"opening",
         {{"t_s", num(f.t_open_s)}, {"marked", f.opening_marked}, {"m_kg", num(f.m_open_kg)}}},
        {"flow_end_t_s", f.t_end_s ? num(*f.t_end_s) : nlohmann::json(nullptr)},
        {"flow_ended", f.flow_ended},
        {"window_closed_before_end", f.window_closed_before_end},
        {"stops_in_window", f.stops_in_window},
        {"flow_end", analysis::to_string(f.flow_end)},
        // Q is the flux of the flowing parts when a stop lies in the window; Q_with_stops is the
        // mean flux over the window with the stops.
        {"window_basis", f.window_basis},
        {"Q_with_stops_kg_s", f.ok ? num(f.Q_with_stops_kg_s) : nlohmann::json(nullptr)},
        {"fill_kg", trial.fill_kg ? num(*trial.fill_kg) : nlohmann::json(nullptr)},
        {"discharged_kg", num(f.discharged_kg)},
        {"curvature", num(f.curvature)},
        {"outliers_removed", f.outliers_removed},
        {"clogs", clogs},
        {"tare_steps",
         [&] {
             nlohmann::json out = nlohmann::json::array();
             for (const auto& st : tares)
                 out.push_back({{"t_s", st.t_s},
                                {"before_kg", st.before},
                                {"after_kg", st.after},
                                {"stitched_by_kg", st.offset}});
             return out;
         }()},
        {"times",
         {{"basis", clock.used ? "balance clock" : "host stamps"},
          {"note", clock.note},
          {"period_s", clock.used ? num(clock.period_s) : nlohmann::json(nullptr)},
          {"period_se_s", clock.used ? num(clock.period_se_s) : nlohmann::json(nullptr)},
          {"jitter_rms_s", clock.used ? num(clock.jitter_rms_s) : nlohmann::json(nullptr)},
          {"jitter_max_s", clock.used ? num(clock.jitter_max_s) : nlohmann::json(nullptr)},
          {"segments", clock.segments},
          {"missed_lines", clock.missed}}},
        {"method", {{"name", flux_method}, {"version", flux_method_version}}},
        {"params",
         {{"window_kg", {config.m_lo_kg, config.m_hi_kg}},
          {"time_window_s", {config.t_delay_s, config.t_len_s}}}},
    };
}

double sample_grams(double value, const std::string& unit, std::int64_t trial_id,
                    std::int64_t sample) {
    auto g = daq::ohaus::to_grams(value, unit);
    if (!g)
        throw BadInput(fmt::format("trial {}: sample {} has unit '{}', which is not a mass",
                                   trial_id, sample, unit));
    return *g;
}

nlohmann::json window_json(const analysis::WindowConfig& w) {
    return {{"window_kg", {w.m_lo_kg, w.m_hi_kg}},
            {"time_window_s", {w.t_delay_s, w.t_len_s}},
            {"onset_skip_s", w.onset_skip_s},
            {"clog_min_s", w.clog_min_s}};
}

analysis::WindowConfig window_from_json(const nlohmann::json& j) {
    analysis::WindowConfig w;
    auto pair = [&](const char* key, double& a, double& b) {
        if (!j.contains(key)) return;
        const auto& v = j[key];
        if (!v.is_array() || v.size() != 2 || !v[0].is_number() || !v[1].is_number())
            throw BadInput(
                fmt::format("analysis_window.{} must be two numbers, not {}", key, v.dump()));
        a = v[0].get<double>(), b = v[1].get<double>();
    };
    if (!j.is_object()) throw BadInput("analysis_window must be an object");
    pair("window_kg", w.m_lo_kg, w.m_hi_kg);
    pair("time_window_s", w.t_delay_s, w.t_len_s);
    if (j.contains("onset_skip_s") && j["onset_skip_s"].is_number())
        w.onset_skip_s = j["onset_skip_s"].get<double>();
    if (j.contains("clog_min_s") && j["clog_min_s"].is_number())
        w.clog_min_s = j["clog_min_s"].get<double>();
    try {
        w.validate();
    } catch (const std::invalid_argument& e) {
        throw BadInput(fmt::format("analysis_window: {}", e.what()));
    }
    return w;
}

analysis::WindowConfig trial_window(db::Database& db, const db::TrialSummary& trial) {
    const auto start = db::load_trial_start(db, trial.id);
    if (start.scenario_json.empty()) return {};
    auto sc = nlohmann::json::parse(start.scenario_json, nullptr, false);
    if (sc.is_object() && sc.contains("analysis_window")) {
        try {
            return window_from_json(sc["analysis_window"]);
        } catch (const InputError& e) {
            throw BadInput(fmt::format("trial {}: {}", trial.id, e.what()));
        }
    }
    return {};
}

TrialAnalysis analyse_trial(db::Database& db, const std::string& id,
                            const std::optional<analysis::WindowConfig>& cfg, TimeBasis times) {
    return analyse_trial(db, db::find_trial(db, id), cfg, times);
}

namespace {
// Recorded in continuous print (CP): acquire's settings say so (a copy keeps them).
bool continuous_stream(db::Database& db, std::int64_t trial_id) {
    auto j =
        nlohmann::json::parse(db::load_trial_start(db, trial_id).settings_json, nullptr, false);
    return j.is_object() && j.value("mode", "") == "continuous";
}
}  // namespace

TrialAnalysis analyse_trial(db::Database& db, const db::TrialSummary& trial,
                            const std::optional<analysis::WindowConfig>& given, TimeBasis times) {
    TrialAnalysis a;
    const analysis::WindowConfig cfg = given ? *given : trial_window(db, trial);
    a.config = cfg;
    a.trial = trial;
    auto s = db::load_samples(db, a.trial.id);
    auto m_kg = masses_kg(s, a.trial.id);
    std::optional<double> mark, supply_end;
    bool rate_low = false;
    std::optional<double> overload, underload;  // the first of each
    for (const auto& e : db::load_events(db, a.trial.id)) {
        if (e.kind == "aperture_opened" && e.t_s) mark = *e.t_s;
        if (e.kind == "supply_ended" && e.t_s) supply_end = *e.t_s;
        rate_low = rate_low || e.kind == "rate_low";
        if (e.kind == "overload" && !overload) overload = e.t_s.value_or(NAN);
        if (e.kind == "underload" && !underload) underload = e.t_s.value_or(NAN);
    }
    if (times == TimeBasis::balance_clock && continuous_stream(db, a.trial.id)) {
        a.clock = analysis::balance_clock(s.t_s);
    } else {
        a.clock.t_s = s.t_s;
        a.clock.note = times == TimeBasis::host ? "host time stamps, as asked (--host-times)"
                                                : "host time stamps: not a continuous stream";
    }
    // A tare or zero pressed mid-trial steps the reading down by the load: stitched, so that the
    // window and the fit see one discharge (the stored samples stay as they came). 0.01 g: the
    // EX602's readability, the least noise a reading has.
    a.tares = analysis::find_tare_steps(a.clock.t_s, m_kg, 1e-5);
    if (!a.tares.empty()) m_kg = analysis::stitch_tares(std::move(m_kg), a.tares);
    // Marks and events stay on the host's clock: the balance's is within its jitter of it.
    a.flux = analysis::analyse_flux(a.clock.t_s, m_kg, mark, cfg, a.trial.fill_kg, supply_end);
    analysis::carry_clock_error(a.flux, a.clock);
    // A recording whose rate fell below its stream's own (acquire's rate_low event).
    if (rate_low) a.flux.flags.emplace_back("rate_low");
    if (!a.tares.empty()) {
        a.flux.flags.emplace_back("tare_stitched");
        for (const auto& st : a.tares)
            a.flux.message += fmt::format(
                "{}the reading fell from {:.2f} g to {:.2f} g at t = {:.1f} s, which no flow does "
                "(a tare or zero pressed on the balance, or the container lifted; the trial's "
                "tare_step event): M(t) after it is stitched on, raised by {:.2f} g",
                a.flux.message.empty() ? "" : "; ", st.before * 1000, st.after * 1000, st.t_s,
                st.offset * 1000);
    }
    // The balance had no reading for a while (its overload or underload lines are no samples:
    // a gap in the record, which the fit does not bridge with invented readings).
    for (const auto& [flag, at, what] :
         {std::tuple{"overload", overload, "over its capacity"},
          std::tuple{"underload", underload, "under its zero range (the pan lifted?)"}}) {
        if (!at) continue;
        a.flux.flags.emplace_back(flag);
        a.flux.message += fmt::format(
            "{}the balance was {} from t = {:.1f} s: no readings while it lasted (the trial's "
            "{} events)",
            a.flux.message.empty() ? "" : "; ", what, *at, flag);
    }
    return a;
}

std::vector<double> masses_g(const db::SampleSeries& s, std::int64_t trial_id) {
    std::vector<double> g(s.value.size());
    for (std::size_t i = 0; i < s.value.size(); ++i)
        g[i] = sample_grams(s.value[i], s.unit(i), trial_id, static_cast<std::int64_t>(i));
    return g;
}

std::vector<double> masses_kg(const db::SampleSeries& s, std::int64_t trial_id) {
    auto kg = masses_g(s, trial_id);
    for (auto& x : kg) x /= 1000.0;
    return kg;
}

std::int64_t store_analysis(db::Database& db, const TrialAnalysis& a) {
    auto j = a.json();
    return db::store_analysis_record(db, {0, db::AnalysisScope::trial, a.trial.id, flux_method,
                                          flux_method_version, j["params"].dump(), j.dump(), ""});
}

std::int64_t store_dem_record(db::Database& db, std::int64_t trial_id, const nlohmann::json& params,
                              const nlohmann::json& results) {
    return db::store_analysis_record(
        db, {0, db::AnalysisScope::trial, trial_id, "dem", "1", params.dump(), results.dump(), ""});
}

void discard_trial(db::Database& db, std::int64_t trial_id) noexcept {
    if (!trial_id) return;
    try {
        db::delete_trial(db, trial_id);
    } catch (...) {
        // The trial stays, marked by its stop record (or as interrupted): nothing is hidden.
    }
}

}  // namespace siloflux::pipeline
