// The moments behind the slope's AR(1) interval (slope_interval, analysis/flux_fit.hpp), apart so
// that a test can check them against their definition and flux_fit.hpp's readers need not see
// them.
#pragma once

#include <vector>

namespace siloflux::analysis {

// The first two moments of Y = e'e and X = e'Ae for residuals e = M eps of AR(1) noise eps
// (unit variance, R_ij = rho^|i-j|) after a fit whose design has the orthonormal basis q1, q2
// (M = I - q1 q1' - q2 q2'), A the lag-1 matrix (1/2 beside the diagonal): EY = tr S, EX =
// tr AS, VY = 2 tr S^2, VX = 2 tr (AS)^2, CXY = 2 tr ASS with S = MRM. O(N) (flux_fit.cpp).
struct QuadraticMoments {
    double EY = 0, EX = 0, VY = 0, VX = 0, CXY = 0;
};
QuadraticMoments quadratic_form_moments(const std::vector<double>& q1,
                                        const std::vector<double>& q2, double rho);

}  // namespace siloflux::analysis
