#include "analysis/flux_laws.hpp"

#include <fmt/format.h>

#include <cmath>
#include <stdexcept>

#include "analysis/least_squares.hpp"

namespace siloflux::analysis {

double free_fall_flux_kg_s(double D_m, double rho, double phi_ff, double g) {
    return M_PI * D_m * D_m / 4.0 * rho * std::sqrt(g * D_m) * phi_ff;
}

const std::vector<LawInfo>& all_laws() {
    static const std::vector<LawInfo> laws = {
        {Law::exponential,
         "exponential",
         "F = 1 - exp(-D/(n d))",
         {"n"},
         {10.0},
         std::vector<double>{13.0}},
        {Law::beverloo,
         "beverloo",
         "Q = C rho_b sqrt(g) (D - k d)^(5/2)",
         {"C", "k"},
         {0.58, 1.5},
         std::vector<double>{0.58, 1.5}},
        {Law::mankoc,
         "mankoc",
         "Q = C rho_b sqrt(g) (D - d)^(5/2) [1 - a1 exp(-a2 (D/d - 1))]",
         {"C", "a1", "a2"},
         {0.58, 0.5, 0.1},
         std::nullopt},
        {Law::benyamine,
         "benyamine",
         "Q = C' A rho_b sqrt(g D) [1 - a1 exp(-a2 D/d)]",
         {"C'", "a1", "a2"},
         {0.75, 0.96, 0.09},
         std::vector<double>{0.75, 0.96, 0.09}},
        {Law::two_parameter,
         "two-parameter",
         "F = [1 - (D/d)^beta] [1 - 4 l/D + 8 l^2/D^2 (1 - exp(-D/2l))]",
         {"beta", "l/d"},
         {-0.63, 1.2},
         std::vector<double>{-0.63, 1.2}},
    };
    return laws;
}

const LawInfo& law_info(Law law) {
    for (const auto& l : all_laws())
        if (l.law == law) return l;
    throw std::invalid_argument("unknown law");
}

double packing_average_ratio(double x) {
    if (!(x > 0)) return 0.0;
    return 1.0 - 4.0 / x + 8.0 / (x * x) * (1.0 - std::exp(-x / 2.0));
}

double beverloo_saturation(double C, double phi_b, double phi_ff) {
    return 4.0 * C * phi_b / (M_PI * phi_ff);
}

double benyamine_saturation(double Cp, double phi_b, double phi_ff) { return Cp * phi_b / phi_ff; }

double law_F(Law law, const std::vector<double>& p, const FluxPoint& pt, double phi_ff) {
    const double D = pt.D_m, d = pt.d_m, x = D / d, g = g_m_s2;
    const double rho_b = pt.rho_kg_m3 * pt.phi_b;
    const double qff = free_fall_flux_kg_s(D, pt.rho_kg_m3, phi_ff);
    switch (law) {
        case Law::exponential:
            return 1.0 - std::exp(-x / p[0]);
        case Law::beverloo: {
            double e = D - p[1] * d;
            return e > 0 ? p[0] * rho_b * std::sqrt(g) * std::pow(e, 2.5) / qff : 0.0;
        }
        case Law::mankoc: {
            double e = D - d;
            if (e <= 0) return 0.0;
            return p[0] * rho_b * std::sqrt(g) * std::pow(e, 2.5) *
                   (1.0 - p[1] * std::exp(-p[2] * (x - 1.0))) / qff;
        }
        case Law::benyamine:
            return p[0] * M_PI * D * D / 4.0 * rho_b * std::sqrt(g * D) *
                   (1.0 - p[1] * std::exp(-p[2] * x)) / qff;
        case Law::two_parameter:
            return (1.0 - std::pow(x, p[0])) * packing_average_ratio(x / p[1]);
    }
    return 0.0;
}

std::vector<double> log_spaced(double lo, double hi, int n) {
    std::vector<double> v;
    for (int i = 0; i < n; ++i)
        v.push_back(n > 1 ? lo * std::pow(hi / lo, static_cast<double>(i) / (n - 1)) : lo);
    return v;
}

LawCurve law_curve(Law law, const std::vector<double>& p, double phi_b, double phi_ff, double lo,
                   double hi, int n) {
    LawCurve c;
    FluxPoint pt;
    pt.d_m = 1e-3;  // (any d: F depends on D/d)
    pt.rho_kg_m3 = 2500;
    pt.phi_b = phi_b;
    c.ratio = log_spaced(lo, hi, n);
    for (double x : c.ratio) {
        pt.D_m = x * pt.d_m;
        c.F.push_back(law_F(law, p, pt, phi_ff));
    }
    return c;
}

LawFit fit_law(Law law, const std::vector<FluxPoint>& pts, double phi_ff) {
    const auto& info = law_info(law);
    LawFit out;
    out.law = law;
    out.name = info.name;
    out.n = static_cast<int>(pts.size());
    Eigen::VectorXd p0(static_cast<Eigen::Index>(info.start.size()));
    for (std::size_t i = 0; i < info.start.size(); ++i)
        p0[static_cast<Eigen::Index>(i)] = info.start[i];
    Residuals res = [&](const Eigen::VectorXd& p, Eigen::VectorXd& r) {
        std::vector<double> pv(p.data(), p.data() + p.size());
        for (std::size_t i = 0; i < pts.size(); ++i)
            r[static_cast<Eigen::Index>(i)] = law_F(law, pv, pts[i], phi_ff) - pts[i].F;
    };
    auto fit = least_squares(res, out.n, p0, fmt::format("the {} law", info.name));
    out.ok = fit.ok;
    out.message = fit.message;
    out.rmse = fit.rmse;
    if (fit.params.size() > 0)
        out.params.assign(fit.params.data(), fit.params.data() + fit.params.size());
    if (fit.se.size() > 0) out.se.assign(fit.se.data(), fit.se.data() + fit.se.size());
    return out;
}

double law_rmse(Law law, const std::vector<double>& p, const std::vector<FluxPoint>& pts,
                double phi_ff) {
    if (pts.empty()) return 0.0;
    double s = 0;
    for (const auto& pt : pts) {
        double r = law_F(law, p, pt, phi_ff) - pt.F;
        s += r * r;
    }
    return std::sqrt(s / static_cast<double>(pts.size()));
}

}  // namespace siloflux::analysis
