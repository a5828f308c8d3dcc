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

// "3 groups for 3 parameters is too few": n of a `noun` (point, group) for p parameters, the
// nouns counted.
std::string too_few_message(std::size_t n, std::size_t p, const std::string& noun);

// `residuals(p, r)` fills r (size n) with the residuals at parameters p.
using Residuals = std::function<void(const Eigen::VectorXd& p, Eigen::VectorXd& r)>;

// `what` names the fit in messages ("the exponential law"). A fit is ok only when
// Levenberg-Marquardt stopped because it converged (a tolerance met, or no further reduction
// possible at machine precision), the parameters are determined (J'J invertible) and every
// number is finite; otherwise `message` says which, naming `what`.
LeastSquaresResult least_squares(const Residuals& residuals, int n, const Eigen::VectorXd& p0,
                                 const std::string& what = "the fit", int max_evaluations = 4000);

}  // namespace siloflux::analysis
