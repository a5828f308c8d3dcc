#include "pipeline/dem_record.hpp"

#include <fmt/format.h>

#include <cmath>

#include "pipeline/errors.hpp"

namespace siloflux::pipeline {

DemRecord DemRecord::from_run(const analysis::FluxResult& q,
                              const sim::dem::ApertureFields::Result& f, double g, double D_m,
                              double rho, double D_over_d, double mass_out_kg) {
    DemRecord r;
    if (q.ok) {
        r.Q_kg_s = q.Q_kg_s;
        r.Q_se_kg_s = q.Q_se_kg_s;
        r.Q_ci95_kg_s = q.Q_ci95_kg_s;
    }
    r.classification = q.classification;
    r.message = q.message;
    r.rule = q.rule;
    r.t0_s = q.t0_s, r.t1_s = q.t1_s, r.m0_kg = q.m0_kg, r.m1_kg = q.m1_kg;
    r.D_over_d = D_over_d;
    r.mass_out_kg = mass_out_kg;
    const double sqrt_gD = std::sqrt(g * D_m);
    auto& a = r.aperture;
    a.snapshots = f.snapshots;
    a.interval_s = std::pair{q.t0_s, q.t1_s};
    a.phi_A = f.phi_A;
    a.uphi_A_m_s = f.uphi_A;
    a.u_phase_A_m_s = f.u_phase_A;
    a.u_area_A_m_s = f.u_area_A;
    a.u_centre_m_s = f.u_centre;
    a.u_phase_A_over_sqrt_gD = f.u_phase_A / sqrt_gD;
    a.u_centre_over_sqrt_gD = f.u_centre / sqrt_gD;
    a.covariance_error = f.covariance_error;
    a.flux_from_fields_kg_s = f.flux_kg_s(rho);
    a.r_m = f.r_m;
    a.phi_r = f.phi_r;
    a.u_r_m_s = f.u_r;
    return r;
}

nlohmann::json DemRecord::to_json() const {
    using nlohmann::json;
    auto opt = [](const auto& v) { return v ? json(*v) : json(nullptr); };
    const auto& a = aperture;
    json ap = {
        {"snapshots", a.snapshots},
        {"interval_s",
         a.interval_s ? json({a.interval_s->first, a.interval_s->second}) : json(nullptr)},
        {"phi_A", a.phi_A},
        {"uphi_A_m_s", a.uphi_A_m_s},
        {"u_phase_A_m_s", a.u_phase_A_m_s},
        {"u_area_A_m_s", opt(a.u_area_A_m_s)},
        {"u_centre_m_s", a.u_centre_m_s},
        {"u_phase_A_over_sqrt_gD", a.u_phase_A_over_sqrt_gD},
        {"u_centre_over_sqrt_gD", opt(a.u_centre_over_sqrt_gD)},
        {"covariance_error", opt(a.covariance_error)},
        {"flux_from_fields_kg_s", a.flux_from_fields_kg_s},
        {"r_m", a.r_m},
        {"phi_r", a.phi_r},
        {"u_r_m_s", a.u_r_m_s},
    };
    return {
        {"Q_kg_s", opt(Q_kg_s)},
        {"Q_se_kg_s", opt(Q_se_kg_s)},
        {"Q_ci95_kg_s", opt(Q_ci95_kg_s)},
        {"Q_interval_kg_s", Q_kg_s && Q_ci95_kg_s
                                ? json({*Q_kg_s - *Q_ci95_kg_s, *Q_kg_s + *Q_ci95_kg_s})
                                : json(nullptr)},
        {"classification", analysis::to_string(classification)},
        {"message", message},
        {"window",
         {{"rule", analysis::to_string(rule)},
          {"t0_s", t0_s},
          {"t1_s", t1_s},
          {"m0_kg", m0_kg},
          {"m1_kg", m1_kg}}},
        {"D_over_d", D_over_d},
        {"mass_out_kg", mass_out_kg},
        {"aperture", ap},
    };
}

namespace {

const nlohmann::json& member(const nlohmann::json& j, const char* key, const std::string& where) {
    if (!j.is_object() || !j.contains(key))
        throw BadInput(fmt::format("the DEM record has no '{}{}'", where, key));
    return j[key];
}

double number(const nlohmann::json& j, const char* key, const std::string& where = "") {
    const auto& v = member(j, key, where);
    if (!v.is_number())
        throw BadInput(
            fmt::format("the DEM record's '{}{}' is not a number: {}", where, key, v.dump()));
    return v.get<double>();
}

// A key that may be absent or null (a record without a flux, an older LIGGGHTS record).
std::optional<double> maybe(const nlohmann::json& j, const char* key,
                            const std::string& where = "") {
    if (!j.is_object() || !j.contains(key) || j[key].is_null()) return std::nullopt;
    return number(j, key, where);
}

std::vector<double> numbers(const nlohmann::json& j, const char* key, const std::string& where) {
    const auto& v = member(j, key, where);
    if (!v.is_array())
        throw BadInput(fmt::format("the DEM record's '{}{}' is not a list", where, key));
    std::vector<double> out;
    for (const auto& x : v) {
        if (!x.is_number())
            throw BadInput(fmt::format("the DEM record's '{}{}' holds {}, not a number", where, key,
                                       x.dump()));
        out.push_back(x.get<double>());
    }
    return out;
}

std::string text(const nlohmann::json& j, const char* key, const std::string& where = "") {
    const auto& v = member(j, key, where);
    if (!v.is_string())
        throw BadInput(fmt::format("the DEM record's '{}{}' is not text", where, key));
    return v.get<std::string>();
}

}  // namespace

DemRecord DemRecord::from_json(const nlohmann::json& j) {
    DemRecord r;
    r.Q_kg_s = maybe(j, "Q_kg_s");
    r.Q_se_kg_s = maybe(j, "Q_se_kg_s");
    r.Q_ci95_kg_s = maybe(j, "Q_ci95_kg_s");
    const auto flow = text(j, "classification");
    const auto cls = analysis::parse_flow_class(flow);
    if (!cls) throw BadInput(fmt::format("the DEM record's classification '{}' is unknown", flow));
    r.classification = *cls;
    r.message = text(j, "message");
    const auto& w = member(j, "window", "");
    const auto rule = text(w, "rule", "window.");
    const auto parsed = analysis::parse_window_rule(rule);
    if (!parsed) throw BadInput(fmt::format("the DEM record's window rule '{}' is unknown", rule));
    r.rule = *parsed;
    r.t0_s = number(w, "t0_s", "window.");
    r.t1_s = number(w, "t1_s", "window.");
    r.m0_kg = maybe(w, "m0_kg", "window.").value_or(0.0);
    r.m1_kg = maybe(w, "m1_kg", "window.").value_or(0.0);
    r.D_over_d = number(j, "D_over_d");
    r.mass_out_kg = number(j, "mass_out_kg");
    const auto& ap = member(j, "aperture", "");
    const std::string at = "aperture.";
    auto& a = r.aperture;
    a.snapshots = static_cast<int>(number(ap, "snapshots", at));
    if (ap.contains("interval_s") && !ap["interval_s"].is_null()) {
        const auto iv = numbers(ap, "interval_s", at);
        if (iv.size() != 2)
            throw BadInput("the DEM record's 'aperture.interval_s' is not two numbers");
        a.interval_s = std::pair{iv[0], iv[1]};
    }
    a.phi_A = number(ap, "phi_A", at);
    a.uphi_A_m_s = number(ap, "uphi_A_m_s", at);
    a.u_phase_A_m_s = number(ap, "u_phase_A_m_s", at);
    a.u_area_A_m_s = maybe(ap, "u_area_A_m_s", at);
    a.u_centre_m_s = number(ap, "u_centre_m_s", at);
    a.u_phase_A_over_sqrt_gD = number(ap, "u_phase_A_over_sqrt_gD", at);
    a.u_centre_over_sqrt_gD = maybe(ap, "u_centre_over_sqrt_gD", at);
    a.covariance_error = maybe(ap, "covariance_error", at);
    a.flux_from_fields_kg_s = number(ap, "flux_from_fields_kg_s", at);
    a.r_m = numbers(ap, "r_m", at);
    a.phi_r = numbers(ap, "phi_r", at);
    a.u_r_m_s = numbers(ap, "u_r_m_s", at);
    return r;
}

}  // namespace siloflux::pipeline
