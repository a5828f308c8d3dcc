#include "analysis/profiles.hpp"

#include <cmath>

#include "analysis/flux_laws.hpp"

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

}  // namespace siloflux::analysis
