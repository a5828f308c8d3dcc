#include "analysis/campaign.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <stdexcept>
#include <tuple>

#include "analysis/least_squares.hpp"

namespace siloflux::analysis {

void CampaignConfig::validate() const {
    if (!(ratio_threshold > 0))
        throw std::invalid_argument(
            fmt::format("the D/d threshold must be > 0, not {}", ratio_threshold));
    if (phi_ff_given && !(*phi_ff_given > 0 && *phi_ff_given < 1))
        throw std::invalid_argument(
            fmt::format("phi_ff must lie between 0 and 1, not {}", *phi_ff_given));
    if (!(g > 0)) throw std::invalid_argument("g must be > 0");
}

namespace {

double mean(const std::vector<double>& v) {
    return v.empty() ? 0.0
                     : std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
}

double sd(const std::vector<double>& v) {
    if (v.size() < 2) return 0.0;
    double m = mean(v), s = 0;
    for (double x : v) s += (x - m) * (x - m);
    return std::sqrt(s / static_cast<double>(v.size() - 1));
}

}  // namespace

const char* to_string(ErrorBasis b) {
    return b == ErrorBasis::between_trials ? "between trials" : "within trials";
}

namespace {
// A group whose numbers cannot be right: what is wrong, and the likely cause, naming its trials.
void flag_implausible(Group& g, const std::string& what) {
    g.implausible.push_back(fmt::format(
        "{}: the grain (its d or density) or the aperture (its D) recorded for trial{} {} is "
        "likely wrong",
        what, g.n == 1 ? "" : "s", fmt::join(g.trial_ids, ", ")));
}
}  // namespace

namespace {

// One group's statistics from its trials: Q's mean and the larger of its two standard errors,
// <phi>_A with and without the velocity factor, and the flags of numbers that cannot be right.
Group group_of(const std::string& grain, double D_m, const std::vector<const TrialQ*>& ts,
               const CampaignConfig& cfg) {
    Group g;
    g.grain = grain;
    g.D_m = D_m;
    g.d_m = ts.front()->d_m;
    g.rho_kg_m3 = ts.front()->rho_kg_m3;
    g.phi_cyl = ts.front()->phi_cyl;
    std::vector<double> qs;
    for (const auto* t : ts) {
        qs.push_back(t->Q_kg_s);
        g.trial_ids.push_back(t->trial_id);
    }
    g.n = static_cast<int>(qs.size());
    g.Q_mean = mean(qs);
    g.Q_sd = sd(qs);
    double var_within = 0;
    for (const auto* t : ts) var_within += t->Q_se_kg_s * t->Q_se_kg_s;
    g.Q_se_within = std::sqrt(var_within) / static_cast<double>(g.n);
    g.Q_se_between = g.n >= 2 ? g.Q_sd / std::sqrt(static_cast<double>(g.n)) : 0.0;
    g.Q_se_basis =
        g.Q_se_between > g.Q_se_within ? ErrorBasis::between_trials : ErrorBasis::within_trials;
    g.Q_se = std::max(g.Q_se_between, g.Q_se_within);
    g.few_trials = g.n < min_trials_per_group;
    double base = M_PI * g.D_m * g.D_m / 4.0 * g.rho_kg_m3 * std::sqrt(cfg.g * g.D_m);
    g.phi_A = g.Q_mean / base;
    g.phi_A_se = g.Q_se / base;
    double vel = 1.0 - 1.0 / g.ratio();
    g.phi_A_vel = vel > 0 ? g.phi_A / vel : 0.0;
    g.phi_A_vel_se = vel > 0 ? g.phi_A_se / vel : 0.0;
    if (g.phi_A > random_close_packing)
        flag_implausible(g, fmt::format("<phi>_A = {:.3f} is above random close packing "
                                        "({:.2f}), which no flow exceeds",
                                        g.phi_A, random_close_packing));
    return g;
}

// Groups: grain batch x aperture diameter, in order of D/d.
std::vector<Group> make_groups(const std::vector<TrialQ>& trials, const CampaignConfig& cfg) {
    std::map<std::tuple<std::string, double>, std::vector<const TrialQ*>> by;
    for (const auto& t : trials) {
        if (!(t.d_m > 0 && t.D_m > 0 && t.rho_kg_m3 > 0))
            throw std::invalid_argument(fmt::format(
                "trial {} lacks its grain diameter, aperture or grain density", t.trial_id));
        by[{t.grain, t.D_m}].push_back(&t);
    }
    std::vector<Group> groups;
    for (const auto& [key, ts] : by)
        groups.push_back(group_of(std::get<0>(key), std::get<1>(key), ts, cfg));
    return groups;
}

// The joint fit of <phi>_A = phi_ff (1 - exp(-D/nd)), over 3 groups or more.
std::optional<PhiFF::Joint> joint_fit(const std::vector<Group>& groups) {
    if (groups.size() < 3) return std::nullopt;
    Residuals res = [&](const Eigen::VectorXd& p, Eigen::VectorXd& r) {
        for (std::size_t i = 0; i < groups.size(); ++i) {
            const auto& g = groups[i];
            r[static_cast<Eigen::Index>(i)] = p[0] * (1.0 - std::exp(-g.ratio() / p[1])) - g.phi_A;
        }
    };
    Eigen::VectorXd p0(2);
    p0 << std::max_element(groups.begin(), groups.end(),
                           [](auto& a, auto& b) { return a.phi_A < b.phi_A; })
              ->phi_A,
        10.0;
    auto fit =
        least_squares(res, static_cast<int>(groups.size()), p0, "the joint fit of phi_ff and n");
    PhiFF::Joint j;
    j.ok = fit.ok && fit.params[0] > 0 && fit.params[0] < 1 && fit.params[1] > 0;
    if (fit.params.size() == 2) {
        j.phi_ff = fit.params[0];
        j.n = fit.params[1];
        j.phi_ff_se = fit.se[0];
        j.n_se = fit.se[1];
        j.rmse = fit.rmse;
    }
    return j;
}

// The mean <phi>_A of the groups above the D/d threshold, and its bias-corrected value.
std::optional<PhiFF::LargeD> large_D_estimate(const std::vector<Group>& groups,
                                              const CampaignConfig& cfg,
                                              const std::optional<PhiFF::Joint>& joint) {
    std::vector<double> big, big_vel, big_ratios;
    for (const auto& g : groups)
        if (g.ratio() > cfg.ratio_threshold) {
            big.push_back(g.phi_A);
            big_vel.push_back(g.phi_A_vel);
            big_ratios.push_back(g.ratio());
        }
    if (big.empty()) return std::nullopt;
    PhiFF::LargeD L;
    L.groups = static_cast<int>(big.size());
    L.value = mean(big);
    double ss = 0;
    for (double v : big) ss += (v - L.value) * (v - L.value);
    L.rmse = std::sqrt(ss / static_cast<double>(big.size()));
    L.se = big.size() >= 2 ? sd(big) / std::sqrt(static_cast<double>(big.size()))
                           : groups.back().phi_A_se;
    L.velocity_corrected = mean(big_vel);
    L.bias_n = joint && joint->ok ? joint->n : 13.0;
    double e = 0;
    for (double x : big_ratios) e += std::exp(-x / L.bias_n);
    const double factor = 1.0 - e / static_cast<double>(big_ratios.size());
    double phi_true = L.value / factor;
    L.bias = phi_true * e / static_cast<double>(big_ratios.size());
    L.corrected = phi_true;
    L.corrected_se = L.se / factor;
    return L;
}

// phi_ff's value, by the first rule that applies: given, the large-D mean (plain or
// bias-corrected), the joint fit. False when none does.
bool choose_phi_ff(PhiFF& pf, const CampaignConfig& cfg) {
    if (cfg.phi_ff_given) {
        pf.value = *cfg.phi_ff_given;
        pf.se = 0;
        pf.method = "given";
    } else if (pf.large_D && cfg.phi_ff_plain_mean) {
        pf.value = pf.large_D->value;
        pf.se = pf.large_D->se;
        pf.method = fmt::format("D/d > {:g}, plain mean", cfg.ratio_threshold);
    } else if (pf.large_D) {
        // The groups above the threshold still carry 1 - exp(-D/nd): their mean, divided by
        // the mean of that factor (the paper's own packing model; n from the joint fit, else 13).
        pf.value = pf.large_D->corrected;
        pf.se = pf.large_D->corrected_se;
        pf.method = fmt::format("D/d > {:g}, bias-corrected (n = {:.3g})", cfg.ratio_threshold,
                                pf.large_D->bias_n);
    } else if (pf.joint && pf.joint->ok) {
        pf.value = pf.joint->phi_ff;
        pf.se = pf.joint->phi_ff_se;
        pf.method = "joint fit";
    } else {
        return false;
    }
    return true;
}

// F = Q/Q_ff for every group, then every law fitted to F and the published ones compared.
void fit_laws(CampaignResult& out, const CampaignConfig& cfg) {
    const double phi_ff = out.phi_ff.value;
    std::vector<FluxPoint> pts;
    for (auto& g : out.groups) {
        g.Q_ff = free_fall_flux_kg_s(g.D_m, g.rho_kg_m3, phi_ff, cfg.g);
        g.F = g.Q_mean / g.Q_ff;
        g.F_se = g.Q_se / g.Q_ff;
        if (g.F > F_implausible)
            flag_implausible(g, fmt::format("F = {:.2f} is above {:.1f}, more than free fall "
                                            "through the aperture passes",
                                            g.F, F_implausible));
        pts.push_back({g.D_m, g.d_m, g.rho_kg_m3, g.phi_cyl, g.F, g.F_se});
    }
    for (const auto& info : all_laws()) {
        auto f = fit_law(info.law, pts, phi_ff);
        if (static_cast<int>(pts.size()) <= static_cast<int>(info.params.size()))
            f.message = too_few_message(pts.size(), info.params.size(), "group");
        out.fits.push_back(f);
        if (info.published)
            out.published.push_back({info.law, info.name, *info.published,
                                     law_rmse(info.law, *info.published, pts, phi_ff)});
    }
}

}  // namespace

CampaignResult analyse_campaign(const std::vector<TrialQ>& trials, const CampaignConfig& cfg) {
    cfg.validate();
    CampaignResult out;
    if (trials.empty()) {
        out.message = "no analysed trials in the campaign";
        return out;
    }
    out.groups = make_groups(trials, cfg);
    std::vector<double> phi_bs;
    for (const auto& g : out.groups) phi_bs.push_back(g.phi_cyl);
    out.phi_b = mean(phi_bs);
    std::sort(out.groups.begin(), out.groups.end(), [](const Group& a, const Group& b) {
        return std::make_tuple(a.ratio(), a.grain) < std::make_tuple(b.ratio(), b.grain);
    });
    // phi_ff. The joint fit first (also used for the bias of the large-D estimate).
    PhiFF& pf = out.phi_ff;
    pf.joint = joint_fit(out.groups);
    pf.large_D = large_D_estimate(out.groups, cfg, pf.joint);
    if (!choose_phi_ff(pf, cfg)) {
        out.message = fmt::format(
            "no group has D/d > {:g} and the joint fit of phi_ff and n needs at least 3 groups "
            "that determine it: phi_ff has to be given",
            cfg.ratio_threshold);
        out.needs_phi_ff = true;
        return out;
    }
    fit_laws(out, cfg);
    out.beverloo_saturation = beverloo_saturation(0.58, out.phi_b, pf.value);
    out.benyamine_saturation = benyamine_saturation(0.75, out.phi_b, pf.value);
    out.ok = true;
    return out;
}

}  // namespace siloflux::analysis
