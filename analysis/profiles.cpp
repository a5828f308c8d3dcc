#include "analysis/profiles.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "analysis/flux_laws.hpp"
#include "analysis/least_squares.hpp"

namespace siloflux::analysis {

double free_fall_velocity(double r, double D, double g) {
    double u = 2.0 * r / D;
    if (u >= 1.0) return 0.0;
    return 1.25 * std::sqrt(g * D) * std::pow(1.0 - u * u, 0.25);
}

double corrected_velocity(double r, double D, double d, double beta, double g) {
    return free_fall_velocity(r, D, g) * (1.0 - std::pow(D / d, beta));
}

double packing_profile(double r, double D, double phi_ff, double l) {
    double R = D / 2.0;
    if (r >= R) return 0.0;
    return phi_ff * (1.0 - std::exp((r - R) / l));
}

double packing_profile_average(double D, double phi_ff, double l) {
    return phi_ff * packing_average_ratio(D / l);
}

double kinetic_mean_free_path(double d, double phi) {
    double N = phi / (M_PI * d * d * d / 6.0);
    return 1.0 / (std::sqrt(2.0) * M_PI * d * d * N);
}

double bin_centroid(double rc, double d, double D) {
    const double a = std::max(0.0, rc - d / 4.0), b = std::min(D / 2.0, rc + d / 4.0);
    if (!(b > a)) return rc;
    return 2.0 / 3.0 * (b * b * b - a * a * a) / (b * b - a * a);
}

namespace {

ApertureFit from(const LeastSquaresResult& f) {
    ApertureFit out;
    out.ok = f.ok;
    out.message = f.message;
    out.rmse = f.rmse;
    out.n = f.n;
    for (Eigen::Index i = 0; i < f.params.size(); ++i) {
        out.params.push_back(f.params[i]);
        out.se.push_back(i < f.se.size() ? f.se[i] : std::nan(""));
    }
    return out;
}

ApertureFit refuse(std::string why) {
    ApertureFit out;
    out.message = std::move(why);
    return out;
}

}  // namespace

ApertureFit fit_wall_normal_packing(const std::vector<PackingProfile>& profiles) {
    std::vector<double> xs, ys;  // x/d, phi
    for (const auto& p : profiles) {
        if (p.r_m.size() != p.phi.size())
            return refuse(fmt::format("the profile of D = {:g} mm has {} radii and {} values",
                                      p.D_m * 1e3, p.r_m.size(), p.phi.size()));
        for (std::size_t i = 0; i < p.r_m.size(); ++i) {
            const double x = (p.D_m / 2.0 - bin_centroid(p.r_m[i], p.d_m, p.D_m)) / p.d_m;
            if (!(x > 0) || !std::isfinite(p.phi[i])) continue;
            xs.push_back(x);
            ys.push_back(p.phi[i]);
        }
    }
    const int n = static_cast<int>(xs.size());
    auto res = [&](const Eigen::VectorXd& q, Eigen::VectorXd& r) {
        for (int i = 0; i < n; ++i) {
            const auto k = static_cast<std::size_t>(i);
            r[i] = q[0] * (1.0 - std::exp(-xs[k] / q[1])) - ys[k];
        }
    };
    Eigen::VectorXd p0(2);
    p0 << (ys.empty() ? 0.56 : *std::max_element(ys.begin(), ys.end())), 1.0;
    return from(least_squares(res, n, p0, "the fit of phi(x) = phi_ff [1 - exp(-x/l)]"));
}

ApertureFit fit_packing_average(const std::vector<double>& ratio, const std::vector<double>& phi) {
    if (ratio.size() != phi.size())
        return refuse(fmt::format("{} values of D/d for {} of <phi>_A", ratio.size(), phi.size()));
    const int n = static_cast<int>(ratio.size());
    auto res = [&](const Eigen::VectorXd& q, Eigen::VectorXd& r) {
        for (int i = 0; i < n; ++i) {
            const auto k = static_cast<std::size_t>(i);
            r[i] = q[0] * packing_average_ratio(ratio[k] / q[1]) - phi[k];
        }
    };
    Eigen::VectorXd p0(2);
    p0 << (phi.empty() ? 0.56 : *std::max_element(phi.begin(), phi.end())), 1.0;
    return from(least_squares(res, n, p0, "the fit of <phi>_A's area-average formula"));
}

ApertureFit fit_velocity_ratio(const std::vector<double>& ratio, const std::vector<double>& u) {
    if (ratio.size() != u.size())
        return refuse(fmt::format("{} values of D/d for {} of <u_z>_A", ratio.size(), u.size()));
    const int n = static_cast<int>(ratio.size());
    auto res = [&](const Eigen::VectorXd& q, Eigen::VectorXd& r) {
        for (int i = 0; i < n; ++i) {
            const auto k = static_cast<std::size_t>(i);
            r[i] = 1.0 - std::pow(ratio[k], q[0]) - u[k];
        }
    };
    Eigen::VectorXd p0(1);
    p0 << -0.5;  // (not the paper's -0.63: the fit finds it, or not)
    return from(least_squares(res, n, p0, "the fit of <u_z>_A / sqrt(gD) = 1 - (D/d)^beta"));
}

}  // namespace siloflux::analysis
