// A campaign: trials grouped by grain batch and aperture; per group the mean Q, F = Q/Q_ff and
// the aperture packing <phi>_A; the free-fall packing phi_ff; and the flux laws fitted to F(D/d).
// Pure numerics; SI units (m, kg/m3, kg/s).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "analysis/flux_laws.hpp"

namespace siloflux::analysis {

// One analysed trial of the campaign: one whose flux the campaign's rule takes (the caller
// applies it, pipeline::campaign_refusal, and counts the others).
struct TrialQ {
    std::int64_t trial_id = 0;
    std::string grain;
    double d_m = 0, D_m = 0, rho_kg_m3 = 0, phi_cyl = 0.6;
    double Q_kg_s = 0, Q_se_kg_s = 0;
};

struct CampaignConfig {
    double ratio_threshold = 50.0;       // phi_ff from the groups with D/d above this
    std::optional<double> phi_ff_given;  // or given (e.g. the paper's DEM value 0.56)
    // phi_ff from the groups above the threshold as their plain mean <phi>_A (the paper's way),
    // rather than corrected for the bias its own packing model predicts (the default).
    bool phi_ff_plain_mean = false;
    double g = g_m_s2;
    void validate() const;  // throws std::invalid_argument naming the field
};

// The paper's minimum of trials per group: a group of fewer is flagged (Group::few_trials).
inline constexpr int min_trials_per_group = 3;
// No flow packs denser than random close packing, and F well above 1 is more than free fall
// through the aperture passes: a group beyond either is flagged (Group::implausible).
inline constexpr double random_close_packing = 0.64;
inline constexpr double F_implausible = 1.2;

// Where a group's error of Q comes from: the larger of the two, never less than its trials' own
// errors imply (two trials that happen to agree give a small sd, not a small error).
enum class ErrorBasis {
    between_trials,  // sd / sqrt(n), the trials' spread
    within_trials,   // sqrt(sum se_i^2) / n, the trials' own errors (also a group of one)
};
const char* to_string(ErrorBasis b);

struct Group {
    std::string grain;
    double d_m = 0, D_m = 0, rho_kg_m3 = 0, phi_cyl = 0;
    std::vector<std::int64_t> trial_ids;
    int n = 0;
    double Q_mean = 0, Q_sd = 0;
    double Q_se_between = 0;  // sd / sqrt(n); 0 for a group of one
    double Q_se_within = 0;   // sqrt(sum se_i^2) / n
    double Q_se = 0;          // the larger of the two
    ErrorBasis Q_se_basis = ErrorBasis::within_trials;
    bool few_trials = false;  // n < min_trials_per_group
    double Q_ff = 0, F = 0, F_se = 0;
    double phi_A = 0, phi_A_se = 0;          // Q / (A rho_g sqrt(gD))
    double phi_A_vel = 0, phi_A_vel_se = 0;  // with the velocity correction (1 - (D/d)^-1) (S.V)
    // Why the group's numbers cannot be right, each naming the likely cause (empty: nothing
    // seen): <phi>_A above random_close_packing, F above F_implausible.
    std::vector<std::string> implausible;
    double ratio() const { return D_m / d_m; }
};

struct PhiFF {
    double value = 0, se = 0;
    // "D/d > 50, bias-corrected (n = 13)" (the default when such groups exist), "D/d > 50,
    // plain mean", "joint fit" (no group above the threshold), or "given".
    std::string method;
    // The estimate from the groups above the threshold, when there are any.
    struct LargeD {
        int groups = 0;
        double value = 0, rmse = 0, se = 0;
        double velocity_corrected = 0;  // the same with <phi>_A velocity-corrected
        // Under F = 1 - exp(-D/nd) the estimate sits low by phi_ff * mean(exp(-D/nd)).
        double bias = 0;
        double bias_n = 13;                      // the n used for the bias
        double corrected = 0, corrected_se = 0;  // value + bias: value / (1 - mean(exp(-D/nd)))
    };
    std::optional<LargeD> large_D;
    // The joint fit of phi_ff and n to <phi>_A = phi_ff (1 - exp(-D/nd)), when >= 3 groups.
    struct Joint {
        bool ok = false;
        double phi_ff = 0, phi_ff_se = 0, n = 0, n_se = 0, rmse = 0;
    };
    std::optional<Joint> joint;
};

struct CampaignResult {
    bool ok = false;
    std::string message;
    // Failed for want of phi_ff alone: no group above the threshold and no joint fit (give it).
    bool needs_phi_ff = false;
    std::vector<Group> groups;
    PhiFF phi_ff;
    std::vector<LawFit> fits;  // every law, fitted
    struct Published {
        Law law;
        std::string name;
        std::vector<double> params;
        double rmse = 0;
    };
    std::vector<Published> published;  // the laws with the paper's parameters, and their RMSE
    double beverloo_saturation = 0, benyamine_saturation = 0;  // at the published C, C'
    double phi_b = 0.6;                                        // the mean phi_cyl used
};

CampaignResult analyse_campaign(const std::vector<TrialQ>& trials,
                                const CampaignConfig& config = {});

}  // namespace siloflux::analysis
