// Nonlinear least squares (Levenberg-Marquardt, Eigen's unsupported module) with parameter
// standard errors from the Jacobian at the solution.
#pragma once

#include <Eigen/Core>

#include <functional>
#include <string>

namespace siloflux::analysis {

struct LeastSquaresResult {
    bool ok = false;
    std::string message;
    Eigen::VectorXd params;  // at the minimum
    Eigen::VectorXd se;      // standard errors: sqrt(diag(s^2 (J'J)^-1)), s^2 = SSR / (n - p)
    double rmse = 0;         // sqrt(SSR / n)
    int n = 0;
};

// `residuals(p, r)` fills r (size n) with the residuals at parameters p.
using Residuals = std::function<void(const Eigen::VectorXd& p, Eigen::VectorXd& r)>;

LeastSquaresResult least_squares(const Residuals& residuals, int n, const Eigen::VectorXd& p0);

}  // namespace siloflux::analysis
