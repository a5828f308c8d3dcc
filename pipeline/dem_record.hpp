// The DEM analysis record of a simulated trial (method "dem", version 1), whichever engine ran
// it, the mini-DEM or LIGGGHTS: the engine's own Q over its steady interval, fitted as `analyze`
// fits a trial's, and the aperture fields averaged over the same interval (the paper's Figs. 3a,
// S2-S5). One type, so that both engines write every field and report/ reads them by name.
#pragma once

#include <nlohmann/json.hpp>

#include <optional>
#include <vector>

#include "analysis/flux_fit.hpp"
#include "sim/dem/aperture_fields.hpp"

namespace siloflux::pipeline {

struct DemRecord {
    // The engine's Q and its errors; nothing when its M(t) gave no window.
    std::optional<double> Q_kg_s, Q_se_kg_s, Q_ci95_kg_s;
    analysis::FlowClass classification = analysis::FlowClass::unclassified;
    std::string message;
    analysis::WindowRule rule = analysis::WindowRule::mass;
    double t0_s = 0, t1_s = 0, m0_kg = 0, m1_kg = 0;  // the window
    double D_over_d = 0;
    double mass_out_kg = 0;

    struct Aperture {
        int snapshots = 0;
        double phi_A = 0, uphi_A_m_s = 0, u_phase_A_m_s = 0, u_centre_m_s = 0;
        double u_phase_A_over_sqrt_gD = 0, flux_from_fields_kg_s = 0;
        // Written by both engines; missing from the LIGGGHTS records imported before the two
        // shared this type, so optional when read.
        std::optional<double> u_area_A_m_s, u_centre_over_sqrt_gD, covariance_error;
        std::optional<std::pair<double, double>> interval_s;
        std::vector<double> r_m, phi_r, u_r_m_s;  // radial profiles
    } aperture;

    // From an engine's M(t) fit and its aperture fields, for an aperture D_m under gravity g, of
    // grains of density rho.
    static DemRecord from_run(const analysis::FluxResult& q,
                              const sim::dem::ApertureFields::Result& f, double g, double D_m,
                              double rho, double D_over_d, double mass_out_kg);
    // The record's keys; an engine adds its own beside them (its run's statistics, a manifest).
    nlohmann::json to_json() const;
    // Throws BadInput naming the first key that is missing or of the wrong type.
    static DemRecord from_json(const nlohmann::json& j);
};

}  // namespace siloflux::pipeline
