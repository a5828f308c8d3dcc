// The flux laws of the paper, as functions of the aperture D, the grain d, the grain density
// rho_g and the bulk packing phi_b, all normalised by the free-fall flux
//   Q_ff = A rho_g sqrt(g D) phi_ff,  A = pi D^2 / 4           (main text, eq. Q_ff)
// so that every law is a curve F(D/d) = Q / Q_ff, the paper's Figs. 4 and S7.
// SI units throughout: m, kg/m3, kg/s.
#pragma once

#include <optional>
#include <string>
#include <vector>

namespace siloflux::analysis {

inline constexpr double g_m_s2 = 9.81;

// One (grain, aperture) point of a campaign.
struct FluxPoint {
    double D_m = 0, d_m = 0, rho_kg_m3 = 0, phi_b = 0.6;
    double F = 0;     // measured Q / Q_ff
    double F_se = 0;  // its standard error (from Q only; phi_ff's is common to all points)
    double ratio() const { return D_m / d_m; }
};

double free_fall_flux_kg_s(double D_m, double rho_kg_m3, double phi_ff, double g = g_m_s2);

enum class Law { exponential, beverloo, mankoc, benyamine, two_parameter };

struct LawInfo {
    Law law;
    const char* name;     // "exponential", ...
    const char* formula;  // for reports
    std::vector<const char*> params;
    std::vector<double> start;                     // starting values for fits
    std::optional<std::vector<double>> published;  // the values the paper quotes
};

const std::vector<LawInfo>& all_laws();
const LawInfo& law_info(Law law);

// F = Q_law / Q_ff at one point, for parameters p (in the order of LawInfo::params; lengths in
// units of d where the law has one: k, l).
//   exponential    F = 1 - exp(-D / (n d))                                  (main text)
//   beverloo       Q = C rho_b sqrt(g) (D - k d)^(5/2), rho_b = rho_g phi_b  (eq. 1)
//   mankoc         Q = C rho_b sqrt(g) (D - d)^(5/2) [1 - a1 exp(-a2 (D/d - 1))]  (S.VI corrected)
//   benyamine      Q = C' A rho_b sqrt(g D) [1 - a1 exp(-a2 D/d)]            (eq. 2)
//   two_parameter  F = [1 - (D/d)^beta] [1 - 4 l/D + 8 l^2/D^2 (1 - exp(-D / 2l))]  (End Matter)
double law_F(Law law, const std::vector<double>& p, const FluxPoint& pt, double phi_ff);

// n points from lo to hi spaced evenly in log (lo alone for n = 1): the abscissae of the curves.
std::vector<double> log_spaced(double lo, double hi, int n);

// A law's F over D/d, at n points spaced evenly in log(D/d) from lo to hi, for grains of bulk
// packing phi_b: the curve the figures and the dashboard draw. F is a function of D/d alone (d
// and the density cancel against Q_ff), so one curve serves every grain of a campaign.
struct LawCurve {
    std::vector<double> ratio, F;
};
LawCurve law_curve(Law law, const std::vector<double>& p, double phi_b, double phi_ff, double lo,
                   double hi, int n);

// The aperture average of the packing profile phi(r) = phi_ff [1 - exp((r - R)/l)]:
//   <phi>_A / phi_ff = 1 - 4 l/D + 8 l^2/D^2 (1 - exp(-D/(2 l)))
double packing_average_ratio(double D_over_l);

// Where Beverloo (and the corrected Mankoc) and Benyamine saturate, normalised by Q_ff:
// 4 C phi_b / (pi phi_ff), and C' phi_b / phi_ff.
double beverloo_saturation(double C, double phi_b, double phi_ff);
double benyamine_saturation(double Cp, double phi_b, double phi_ff);

struct LawFit {
    Law law = Law::exponential;
    std::string name;
    bool ok = false;
    std::string message;
    std::vector<double> params, se;
    double rmse = 0;  // of F
    int n = 0;
};

// Least squares of F over the points (unweighted, as the paper's RMSE is of F).
LawFit fit_law(Law law, const std::vector<FluxPoint>& pts, double phi_ff);
// The RMSE of F for given parameters (e.g. the published ones).
double law_rmse(Law law, const std::vector<double>& p, const std::vector<FluxPoint>& pts,
                double phi_ff);

}  // namespace siloflux::analysis
