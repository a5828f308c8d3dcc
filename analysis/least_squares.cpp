#include "analysis/least_squares.hpp"

#include <fmt/format.h>

#include <Eigen/Dense>
#include <unsupported/Eigen/NonLinearOptimization>
#include <unsupported/Eigen/NumericalDiff>

#include <cmath>

namespace siloflux::analysis {

namespace {

struct Functor {
    using Scalar = double;
    enum { InputsAtCompileTime = Eigen::Dynamic, ValuesAtCompileTime = Eigen::Dynamic };
    using InputType = Eigen::VectorXd;
    using ValueType = Eigen::VectorXd;
    using JacobianType = Eigen::MatrixXd;

    const Residuals* f;
    int p, n;
    int inputs() const { return p; }
    int values() const { return n; }
    int operator()(const Eigen::VectorXd& x, Eigen::VectorXd& r) const {
        r.resize(n);
        (*f)(x, r);
        for (int i = 0; i < n; ++i)
            if (!std::isfinite(r[i])) r[i] = 1e6;  // outside the model's domain: push back
        return 0;
    }
};

}  // namespace

std::string too_few_message(std::size_t n, std::size_t p, const std::string& noun) {
    return fmt::format("{} {}{} for {} parameter{} is too few", n, noun, n == 1 ? "" : "s", p,
                       p == 1 ? "" : "s");
}

LeastSquaresResult least_squares(const Residuals& residuals, int n, const Eigen::VectorXd& p0,
                                 const std::string& what, int max_evaluations) {
    LeastSquaresResult out;
    const int p = static_cast<int>(p0.size());
    out.n = n;
    if (n <= p) {
        out.message = fmt::format(
            "{}: {}", what,
            too_few_message(static_cast<std::size_t>(n), static_cast<std::size_t>(p), "point"));
        return out;
    }
    Functor fun{&residuals, p, n};
    Eigen::NumericalDiff<Functor, Eigen::Central> diff(fun);
    Eigen::LevenbergMarquardt<Eigen::NumericalDiff<Functor, Eigen::Central>> lm(diff);
    lm.parameters.maxfev = max_evaluations;
    lm.parameters.xtol = 1e-12;
    lm.parameters.ftol = 1e-12;
    Eigen::VectorXd x = p0;
    auto status = lm.minimize(x);
    Eigen::VectorXd r(n);
    fun(x, r);
    double ssr = r.squaredNorm();
    out.params = x;
    out.rmse = std::sqrt(ssr / n);
    Eigen::MatrixXd J(n, p);
    diff.df(x, J);
    Eigen::MatrixXd JtJ = J.transpose() * J;
    Eigen::FullPivLU<Eigen::MatrixXd> lu(JtJ);
    if (!lu.isInvertible()) {
        out.message = fmt::format(
            "{}: the parameters are not determined by the data (singular Jacobian)", what);
        out.se = Eigen::VectorXd::Constant(p, std::nan(""));
        return out;
    }
    Eigen::MatrixXd cov = lu.inverse() * (ssr / (n - p));
    out.se = cov.diagonal().cwiseMax(0.0).cwiseSqrt();
    namespace lms = Eigen::LevenbergMarquardtSpace;
    // Converged: a tolerance met (1-4), or none can be met any better at machine precision
    // (6-8, MINPACK's "no further reduction is possible"). Not: too many evaluations (5),
    // improper input (0), stopped by the user (9) or still running.
    const bool converged =
        (status >= lms::RelativeReductionTooSmall && status <= lms::CosinusTooSmall) ||
        (status >= lms::FtolTooSmall && status <= lms::GtolTooSmall);
    const bool finite = x.allFinite() && out.se.allFinite() && std::isfinite(out.rmse);
    out.ok = converged && finite;
    if (!converged)
        out.message = status == lms::TooManyFunctionEvaluation
                          ? fmt::format(
                                "{} did not converge: Levenberg-Marquardt stopped after {} "
                                "evaluations without meeting its tolerances",
                                what, max_evaluations)
                          : fmt::format("{} did not converge (Levenberg-Marquardt status {})", what,
                                        static_cast<int>(status));
    else if (!finite)
        out.message = fmt::format("{} gave numbers that are not finite", what);
    return out;
}

}  // namespace siloflux::analysis
