#include "analysis/flux_fit.hpp"
#include "analysis/ar1_moments.hpp"

#include <fmt/format.h>
#include <boost/math/distributions/students_t.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <stdexcept>

namespace siloflux::analysis {

void WindowConfig::validate() const {
    if (!(m_lo_kg >= 0.0 && m_hi_kg > m_lo_kg))
        throw std::invalid_argument(fmt::format(
            "mass window must satisfy 0 <= low < high, not {},{} kg", m_lo_kg, m_hi_kg));
    if (!(t_delay_s >= 0.0)) throw std::invalid_argument("time window delay must be >= 0 s");
    if (!(t_len_s > 0.0)) throw std::invalid_argument("time window length must be > 0 s");
    if (!(clog_min_s > 0.0)) throw std::invalid_argument("clog minimum must be > 0 s");
}

const char* to_string(WindowRule r) {
    switch (r) {
        case WindowRule::mass:
            return "mass";
        case WindowRule::time:
            return "time";
        case WindowRule::steady_stretch:
            return "steady-stretch";
    }
    return "mass";
}

std::optional<WindowRule> parse_window_rule(std::string_view s) {
    for (auto r : {WindowRule::mass, WindowRule::time, WindowRule::steady_stretch})
        if (s == to_string(r)) return r;
    return std::nullopt;
}

namespace {
constexpr std::array<const char*, 7> flow_class_name = {
    "", "no_flow", "clogged", "intermittent", "drained", "ended", "steady"};
constexpr std::array<const char*, 4> flow_end_name = {"", "drained", "clogged", "ended"};
}  // namespace

const char* to_string(FlowClass c) { return flow_class_name.at(static_cast<std::size_t>(c)); }
const char* to_string(FlowEnd e) { return flow_end_name.at(static_cast<std::size_t>(e)); }

std::optional<FlowClass> parse_flow_class(std::string_view s) {
    for (std::size_t i = 0; i < flow_class_name.size(); ++i)
        if (s == flow_class_name[i]) return static_cast<FlowClass>(i);
    return std::nullopt;
}

LinearFit fit_line(const std::vector<double>& x, const std::vector<double>& y, std::size_t i0,
                   std::size_t i1) {
    LinearFit f;
    f.n = i1 > i0 ? i1 - i0 : 0;
    if (f.n < 3) return f;
    double n = static_cast<double>(f.n);
    double mx = 0, my = 0;
    for (std::size_t i = i0; i < i1; ++i) mx += x[i], my += y[i];
    mx /= n;
    my /= n;
    double sxx = 0, sxy = 0, syy = 0;
    for (std::size_t i = i0; i < i1; ++i) {
        double dx = x[i] - mx, dy = y[i] - my;
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    if (sxx <= 0) return f;
    f.slope = sxy / sxx;
    f.intercept = my - f.slope * mx;
    double sse = 0;
    for (std::size_t i = i0; i < i1; ++i) {
        double r = y[i] - (f.intercept + f.slope * x[i]);
        sse += r * r;
    }
    f.residual_sd = std::sqrt(sse / (n - 2));
    f.slope_se = std::sqrt(sse / (n - 2) / sxx);
    f.r2 = syy > 0 ? 1.0 - sse / syy : 1.0;
    return f;
}

double median(std::vector<double> v) {
    if (v.empty()) return 0;
    auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
    std::nth_element(v.begin(), mid, v.end());
    double m = *mid;
    if (v.size() % 2 == 0) m = (m + *std::max_element(v.begin(), mid)) / 2.0;
    return m;
}

namespace {

// Median of three: removes isolated spikes for the detection steps (never for the fit).
std::vector<double> median3(const std::vector<double>& m) {
    std::vector<double> out(m);
    for (std::size_t i = 1; i + 1 < m.size(); ++i) {
        double a = m[i - 1], b = m[i], c = m[i + 1];
        out[i] = std::max(std::min(a, b), std::min(std::max(a, b), c));
    }
    return out;
}

std::size_t first_at_or_after(const std::vector<double>& t, double x) {
    return static_cast<std::size_t>(std::lower_bound(t.begin(), t.end(), x) - t.begin());
}

// Relative change of the slope across [i0, i1) from a quadratic fit: 0 for a straight line.
double curvature(const std::vector<double>& t, const std::vector<double>& m, std::size_t i0,
                 std::size_t i1) {
    if (i1 - i0 < 5) return 0;
    double tc = 0;
    for (std::size_t i = i0; i < i1; ++i) tc += t[i];
    tc /= static_cast<double>(i1 - i0);
    double s[5] = {0, 0, 0, 0, 0}, r[3] = {0, 0, 0};
    for (std::size_t i = i0; i < i1; ++i) {
        double x = t[i] - tc, p = 1;
        for (int k = 0; k < 5; ++k) {
            s[k] += p;
            if (k < 3) r[k] += p * m[i];
            p *= x;
        }
    }
    // Normal equations [s0 s1 s2; s1 s2 s3; s2 s3 s4] [a b c] = [r0 r1 r2], by Cramer's rule.
    auto det3 = [](double a, double b, double c, double d, double e, double f, double g, double h,
                   double k) {
        return a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g);
    };
    double D = det3(s[0], s[1], s[2], s[1], s[2], s[3], s[2], s[3], s[4]);
    if (std::abs(D) < 1e-300) return 0;
    double Db = det3(s[0], r[0], s[2], s[1], r[1], s[3], s[2], r[2], s[4]);
    double Dc = det3(s[0], s[1], r[0], s[1], s[2], r[1], s[2], s[3], r[2]);
    double b = Db / D, c = Dc / D;
    if (b == 0) return 0;
    return 2.0 * c * (t[i1 - 1] - t[i0]) / b;
}

// sum_j rho^|i-j| v_j for all i (the AR(1) correlation matrix times v), by the forward and
// backward recursions f_i = v_i + rho f_(i-1), g_i = v_i + rho g_(i+1): O(N).
std::vector<double> ar1_times(const std::vector<double>& v, double rho) {
    const std::size_t N = v.size();
    std::vector<double> f(N), g(N), out(N);
    for (std::size_t i = 0; i < N; ++i) f[i] = v[i] + (i ? rho * f[i - 1] : 0.0);
    for (std::size_t i = N; i-- > 0;) g[i] = v[i] + (i + 1 < N ? rho * g[i + 1] : 0.0);
    for (std::size_t i = 0; i < N; ++i) out[i] = f[i] + g[i] - v[i];
    return out;
}

// (A v)_i = (v_(i-1) + v_(i+1)) / 2: e'Ae is the lag-1 autocovariance sum.
std::vector<double> lag1_times(const std::vector<double>& v) {
    const std::size_t N = v.size();
    std::vector<double> out(N, 0.0);
    for (std::size_t i = 0; i < N; ++i) {
        if (i) out[i] += 0.5 * v[i - 1];
        if (i + 1 < N) out[i] += 0.5 * v[i + 1];
    }
    return out;
}

double dot(const std::vector<double>& a, const std::vector<double>& b) {
    return std::inner_product(a.begin(), a.end(), b.begin(), 0.0);
}

}  // namespace

// S = M R M with M = I - P, P = QQ', and B = M A M = A - W with W = PA + AP - PAP = U G U',
// U = [q1 q2 Aq1 Aq2], G = [[-Q'AQ, I], [I, 0]] (rank 4). Then
//   tr S    = N - sum_k q_k'Rq_k
//   tr AS   = tr AR - tr G (U'RU)
//   tr S^2  = tr R^2 - 2 sum_k |Rq_k|^2 + sum_kl (q_k'Rq_l)^2
//   tr ASS  = tr BRMR = tr AR^2 - tr G (U'R^2U) - sum_k (Rq_k)' B (Rq_k)
//   tr ASAS = tr BRBR = tr ARAR - 2 tr G (U'RARU) + tr G (U'RU) G (U'RU)
// and the traces of R and A alone in closed form (R is Toeplitz, A the two shifts' mean):
//   tr AR = (N - 1) rho, (R^2)_ii = G(i) + G(N-1-i) - 1, (R^2)_(i,i-1) = rho [G(i-1) + G(N-1-i)]
//   with G(n) = sum_(m=0..n) rho^2m, and tr ARAR = (T1 + T2) / 2,
//   T1 = sum_k (N-1-|k|) rho^(2 max(|k|,1)), T2 = sum_k (N-1-|k|) rho^(2|k|), |k| <= N-2.
// Every term is O(N): a few products by R (ar1_times) and A (lag1_times), and 4x4 matrices.
QuadraticMoments quadratic_form_moments(const std::vector<double>& q1,
                                        const std::vector<double>& q2, double rho) {
    const std::size_t N = q1.size();
    QuadraticMoments m;
    if (N < 2) return m;
    const double Nd = static_cast<double>(N);
    const std::vector<double>* U[4];
    const std::vector<double> a1 = lag1_times(q1), a2 = lag1_times(q2);
    U[0] = &q1, U[1] = &q2, U[2] = &a1, U[3] = &a2;
    std::vector<double> RU[4];
    for (int a = 0; a < 4; ++a) RU[a] = ar1_times(*U[a], rho);
    std::vector<double> ARU[4];
    for (int a = 0; a < 4; ++a) ARU[a] = lag1_times(RU[a]);
    double URU[4][4], UR2U[4][4], URARU[4][4];
    for (int a = 0; a < 4; ++a)
        for (int b = 0; b < 4; ++b) {
            URU[a][b] = dot(RU[a], *U[b]);
            UR2U[a][b] = dot(RU[a], RU[b]);
            URARU[a][b] = dot(RU[a], ARU[b]);
        }
    const double QAQ[2][2] = {{dot(q1, a1), dot(q1, a2)}, {dot(q2, a1), dot(q2, a2)}};
    double G[4][4] = {};
    for (int k = 0; k < 2; ++k)
        for (int l = 0; l < 2; ++l) G[k][l] = -QAQ[k][l];
    G[0][2] = G[1][3] = G[2][0] = G[3][1] = 1.0;
    auto tr_G = [&](const double X[4][4]) {  // tr(G X)
        double s = 0;
        for (int a = 0; a < 4; ++a)
            for (int b = 0; b < 4; ++b) s += G[a][b] * X[b][a];
        return s;
    };
    double GX[4][4] = {};  // G (U'RU)
    for (int a = 0; a < 4; ++a)
        for (int b = 0; b < 4; ++b)
            for (int c = 0; c < 4; ++c) GX[a][b] += G[a][c] * URU[c][b];
    double trGXGX = 0;
    for (int a = 0; a < 4; ++a)
        for (int b = 0; b < 4; ++b) trGXGX += GX[a][b] * GX[b][a];

    // The closed forms of R and A alone.
    const double r2 = rho * rho;
    std::vector<double> Gs(N);  // G(n) = sum_(m<=n) rho^2m
    double p = 1.0, acc = 0.0;
    for (std::size_t n = 0; n < N; ++n) {
        acc += p;
        Gs[n] = acc;
        p *= r2;
    }
    double trR2 = 0, trAR2 = 0;
    for (std::size_t i = 0; i < N; ++i) {
        trR2 += Gs[i] + Gs[N - 1 - i] - 1.0;
        if (i >= 1) trAR2 += rho * (Gs[i - 1] + Gs[N - 1 - i]);
    }
    double T1 = 0, T2 = 0;
    p = 1.0;  // rho^2|k|
    for (std::size_t k = 0; k + 2 <= N; ++k) {
        const double w = (Nd - 1.0 - static_cast<double>(k)) * (k == 0 ? 1.0 : 2.0);
        T2 += w * p;
        T1 += w * (k == 0 ? r2 : p);
        p *= r2;
    }
    const double trARAR = 0.5 * (T1 + T2);
    const double trAR = (Nd - 1.0) * rho;

    // sum_k (Rq_k)' B (Rq_k), B v = A v - U G U' v.
    double RqBRq = 0;
    for (int k = 0; k < 2; ++k) {
        const auto& v = RU[k];
        double Uv[4], GUv[4] = {};
        for (int a = 0; a < 4; ++a) Uv[a] = dot(*U[a], v);
        for (int a = 0; a < 4; ++a)
            for (int b = 0; b < 4; ++b) GUv[a] += G[a][b] * Uv[b];
        double w = dot(v, ARU[k]);  // v'Av
        for (int a = 0; a < 4; ++a) w -= Uv[a] * GUv[a];
        RqBRq += w;
    }
    m.EY = Nd - URU[0][0] - URU[1][1];
    m.EX = trAR - tr_G(URU);
    const double trS2 = trR2 - 2.0 * (UR2U[0][0] + UR2U[1][1]) + URU[0][0] * URU[0][0] +
                        2.0 * URU[0][1] * URU[1][0] + URU[1][1] * URU[1][1];
    const double trASS = trAR2 - tr_G(UR2U) - RqBRq;
    const double trASAS = trARAR - 2.0 * tr_G(URARU) + trGXGX;
    m.VY = 2.0 * trS2;
    m.VX = 2.0 * trASAS;
    m.CXY = 2.0 * trASS;
    return m;
}

// The slope's standard error when the residuals are serially correlated, as the balance's
// filter makes them. The residuals are modelled as AR(1), e_i = rho e_(i-1) + w_i (exact for a
// first-order filter sampled at a fixed rate, white noise for rho = 0). Then
//   var(slope) = s^2 x' R x / (x'x)^2,  R_ij = rho^|i-j|,  x = times about their mean.
// rho is not the raw lag-1 autocorrelation of the residuals, which fitting the line biases
// low (badly so for short windows): it is the rho whose expected residual autocorrelation,
// E[e'Ae] / E[e'e] with e = M eps, M = I - H the residual maker, equals the observed one.
// With H = QQ' (Q: orthonormal basis of [1, t]):
//   E[e'e]  = N - tr(Q'RQ)
//   E[e'Ae] = (N - 1) rho - 2 tr(Q'ARQ) + tr((Q'AQ)(Q'RQ)).
// s^2 = e'e / (N - tr(Q'RQ)) is then unbiased.
//
// Degrees of freedom (Satterthwaite): the estimated variance V = e'e h(rho), h = x'Rx / ((N -
// tr(Q'RQ)) (x'x)^2), is uncertain through e'e and through rho. Its relative variance is
//   2 / nu_s + (d ln h / d rho)^2 var(rho),
// with nu_s = N (1 - rho^2) / (1 + rho^2) - 2 the degrees of freedom of a sum of squares of
// AR(1) residuals, and var(rho) = [(1 - rho^2) / N] / g'(rho)^2: Bartlett's variance of the
// observed lag-1 autocorrelation carried through the bias correction g (the expected
// autocorrelation as a function of rho; g' < 1 for short windows, so rho is less certain
// than the raw autocorrelation). Then nu = 2 / (relative variance), and the 95 % half-width is
// Student's t quantile at nu (Boost.Math) times the standard error. Leaving out the second
// term, as an earlier version did, made the interval cover 92 % instead of 95 %.
SlopeInterval slope_interval(const std::vector<double>& t, const std::vector<double>& m) {
    SlopeInterval out;
    const std::size_t N = std::min(t.size(), m.size());
    out.fit = fit_line(t, m, 0, N);
    if (out.fit.n < 3 || !(out.fit.slope == out.fit.slope)) return out;
    const auto& fit = out.fit;
    const double Nd = static_cast<double>(N);
    const double mt =
        std::accumulate(t.begin(), t.begin() + static_cast<std::ptrdiff_t>(N), 0.0) / Nd;
    std::vector<double> x(N), e(N);
    for (std::size_t i = 0; i < N; ++i) {
        x[i] = t[i] - mt;
        e[i] = m[i] - (fit.intercept + fit.slope * t[i]);
    }
    const double sxx = dot(x, x);
    if (!(sxx > 0)) return out;
    const double ee = dot(e, e);
    double eAe = 0;
    for (std::size_t i = 1; i < N; ++i) eAe += e[i] * e[i - 1];
    const double rho_obs = ee > 0 ? eAe / ee : 0.0;

    std::vector<double> q1(N, 1.0 / std::sqrt(Nd)), q2(N);
    for (std::size_t i = 0; i < N; ++i) q2[i] = x[i] / std::sqrt(sxx);
    const std::vector<double>* q[2] = {&q1, &q2};
    std::vector<double> Aq[2] = {lag1_times(q1), lag1_times(q2)};
    double QAQ[2][2];
    for (int k = 0; k < 2; ++k)
        for (int l = 0; l < 2; ++l) QAQ[k][l] = dot(*q[k], Aq[l]);

    auto moments = [&](double rho, double& e_ee, double& e_eAe) {
        std::vector<double> Rq[2] = {ar1_times(q1, rho), ar1_times(q2, rho)};
        double QRQ[2][2], trQRQ = 0, trQARQ = 0, trProd = 0;
        for (int k = 0; k < 2; ++k)
            for (int l = 0; l < 2; ++l) QRQ[k][l] = dot(*q[k], Rq[l]);
        for (int k = 0; k < 2; ++k) {
            trQRQ += QRQ[k][k];
            trQARQ += dot(Aq[k], Rq[k]);
            for (int l = 0; l < 2; ++l) trProd += QAQ[k][l] * QRQ[l][k];
        }
        e_ee = Nd - trQRQ;
        e_eAe = (Nd - 1.0) * rho - 2.0 * trQARQ + trProd;
    };
    auto expected_rho = [&](double rho) {
        double a = 0, b = 0;
        moments(rho, a, b);
        return b / a;
    };
    // h(rho): the estimated variance per unit of e'e.
    auto h = [&](double rho) {
        double a = 0, b = 0;
        moments(rho, a, b);
        return dot(x, ar1_times(x, rho)) / (a * sxx * sxx);
    };
    // The rho in [ar1_rho_min, ar1_rho_max] whose expected autocorrelation is `target` (increasing
    // in rho): regula falsi with the Illinois step, to 1e-10 in the autocorrelation.
    auto solve = [&](double target) {
        double a = ar1_rho_min, b = ar1_rho_max, fa = expected_rho(a) - target,
               fb = expected_rho(b) - target;
        if (fb <= 0) return b;
        if (fa >= 0) return a;
        int side = 0;
        for (int it = 0; it < 60; ++it) {
            const double c = (a * fb - b * fa) / (fb - fa), fc = expected_rho(c) - target;
            if (std::abs(fc) < 1e-10 || b - a < 1e-12) return c;
            if (fc < 0) {
                a = c, fa = fc;
                if (side == -1) fb *= 0.5;
                side = -1;
            } else {
                b = c, fb = fc;
                if (side == 1) fa *= 0.5;
                side = 1;
            }
        }
        return 0.5 * (a + b);
    };
    double rho = solve(rho_obs);
    // Second order: E[X/Y] is not E[X]/E[Y]. With the moments of X and Y,
    //   E[X/Y] ~ EX/EY - cov(X,Y)/EY^2 + EX var(Y)/EY^3.
    // The correction varies slowly with rho: it is taken at the first-order root, and the
    // corrected equation solved as the first.
    if (rho < ar1_rho_max) {
        const auto qm = quadratic_form_moments(q1, q2, rho);
        const double delta = -qm.CXY / (qm.EY * qm.EY) + qm.EX * qm.VY / (qm.EY * qm.EY * qm.EY);
        rho = solve(rho_obs - delta);
    }
    out.rho_at_limit = rho >= ar1_rho_max;
    out.rho = rho;
    const double V = ee * h(rho);
    out.se = std::sqrt(std::max(V, 0.0));

    // Satterthwaite degrees of freedom (see above), by central differences in rho.
    const double d = 1e-4, ra = std::max(rho - d, ar1_rho_min), rb = std::min(rho + d, ar1_rho_max);
    const double dlogh = (std::log(h(rb)) - std::log(h(ra))) / (rb - ra);
    const double g_slope = std::max((expected_rho(rb) - expected_rho(ra)) / (rb - ra), 0.05);
    const auto qf = quadratic_form_moments(q1, q2, rho);
    // r = X / Y, X = e'Ae, Y = e'e: delta-method variance, and its covariance with Y.
    const double EY = qf.EY, EX = qf.EX;
    const double var_r = qf.VX / (EY * EY) - 2.0 * EX * qf.CXY / (EY * EY * EY) +
                         EX * EX * qf.VY / (EY * EY * EY * EY);
    const double cov_Yr = qf.CXY / EY - EX * qf.VY / (EY * EY);
    const double var_rho = std::max(var_r, 0.0) / (g_slope * g_slope);
    const double cov_logY_rho = cov_Yr / (EY * g_slope);
    const double rel = qf.VY / (EY * EY) + dlogh * dlogh * var_rho + 2.0 * dlogh * cov_logY_rho;
    out.dof = rel > 0 ? 2.0 / rel : 1e6;
    if (out.dof < dof_min) {
        out.dof = dof_min;
        out.dof_at_floor = true;
    }
    const boost::math::students_t student(out.dof);
    out.ci95 = boost::math::quantile(student, 0.975) * out.se;
    out.method = fmt::format("ols-ar1(rho={:.3f}, bias-corrected, Satterthwaite dof)", rho);
    return out;
}

namespace {

void slope_uncertainty(const std::vector<double>& t, const std::vector<double>& m, FluxResult& r) {
    auto s = slope_interval(t, m);
    r.Q_se_kg_s = s.se;
    r.dof = s.dof;
    r.Q_ci95_kg_s = s.ci95;
    r.se_method = s.method;
    r.rho = s.rho;
    if (s.rho_at_limit) r.flags.emplace_back("rho_at_limit");
    if (s.dof_at_floor) r.flags.emplace_back("dof_at_floor");
    if (s.dof < 3) r.flags.emplace_back("few_dof");
}

// The stages of analyse_flux, in the order it runs them: refusal, noise, opening, stops, window,
// flowing samples, fit, curvature, messages. Each reads the record and what the stages before it
// found, and writes its part of the FluxResult.

// The record as the stages see it: times, readings, and the readings with isolated spikes taken
// out (median of three) for the detection steps; never for the fit.
struct Record {
    const std::vector<double>& t;
    const std::vector<double>& m;
    std::size_t n;
    std::vector<double> mf;
};

// Why a record cannot be analysed at all, or an empty text. Equal times are data, not an error:
// lines that complete in one read (a host stalled for a moment, two poll answers together) share
// that read's time stamp.
std::string refusal(const std::vector<double>& t, const std::vector<double>& m, std::size_t n) {
    if (n < 10) return fmt::format("too few samples ({}) to analyse", n);
    for (std::size_t i = 1; i < n; ++i)
        if (!(t[i] >= t[i - 1])) return fmt::format("sample times go backwards at sample {}", i);
    if (!(t[n - 1] > t[0])) return "all samples have the same time";
    for (std::size_t i = 0; i < n; ++i)
        if (!std::isfinite(m[i]) || !std::isfinite(t[i]))
            return fmt::format("sample {} is not a finite number", i);
    return {};
}

// The reading's noise, from the first differences of the quiet start (robust: MAD), and the
// rise that counts as progress (`thr`). `quiet_end` is the first sample after the quiet start.
struct Noise {
    std::size_t quiet_end = 0;
    double thr = 0;
};

Noise reading_noise(const Record& rec, std::optional<double> marked_open_s) {
    const auto& t = rec.t;
    const auto& m = rec.m;
    Noise noise;
    noise.quiet_end =
        marked_open_s ? first_at_or_after(t, *marked_open_s) : first_at_or_after(t, t[0] + 1.0);
    noise.quiet_end =
        std::clamp<std::size_t>(noise.quiet_end, std::min<std::size_t>(5, rec.n), rec.n);
    std::vector<double> d;
    for (std::size_t i = 1; i < noise.quiet_end; ++i) d.push_back(std::abs(m[i] - m[i - 1]));
    double sigma = 1.4826 * median(d) / std::sqrt(2.0);
    noise.thr = std::max(6.0 * sigma, 0.5e-3);  // 0.5 g: 50 steps of the 0.01 g display
    return noise;
}

// The opening: the operator's mark, else the first sample of a sustained rise. Sets the
// opening's time and mass; returns its sample, or n when the mass never rose (no flow).
std::size_t find_opening(const Record& rec, const Noise& noise, std::optional<double> marked_open_s,
                         FluxResult& r) {
    const auto& t = rec.t;
    const auto& mf = rec.mf;
    const std::size_t n = rec.n;
    std::size_t i_open = n;
    if (marked_open_s) {
        r.opening_marked = true;
        r.t_open_s = *marked_open_s;
        i_open = std::min(first_at_or_after(t, *marked_open_s), n - 1);
        std::vector<double> before;
        for (std::size_t i = 0; i < n && t[i] <= *marked_open_s; ++i)
            if (t[i] >= *marked_open_s - 0.5) before.push_back(mf[i]);
        r.m_open_kg = before.empty() ? mf[i_open] : median(before);
        bool rises = false;
        for (std::size_t i = i_open; i < n; ++i) rises = rises || mf[i] - r.m_open_kg > noise.thr;
        if (!rises) i_open = n;
    } else {
        std::vector<double> base(
            mf.begin(),
            mf.begin() + static_cast<std::ptrdiff_t>(std::max<std::size_t>(noise.quiet_end, 1)));
        const double baseline = median(base);
        for (std::size_t i = 1; i + 2 < n; ++i) {
            if (mf[i] - baseline > noise.thr && mf[i + 1] - baseline > noise.thr &&
                mf[i + 2] - baseline > noise.thr) {
                i_open = i - 1;
                break;
            }
        }
        r.m_open_kg = baseline;
        if (i_open < n) r.t_open_s = t[i_open];
    }
    return i_open;
}

// The stops and the end of the flow, and the flow's name. Progress points are samples where
// the (spike-free) reading has risen by `thr` over the last progress point. A gap between two of
// them of at least clog_min_s (and at least the time the mean flux needs to rise by thr, so that
// a slow steady flow is not a clog) is a stop; a record that ends in such a gap has seen the end
// of the flow, at the last progress point. (The reading drops when the flow stops, as the
// stream's impact force goes; the running level ignores that drop.)
void find_stops(const Record& rec, double thr, std::size_t i_open, const WindowConfig& cfg,
                std::optional<double> fill_kg, std::optional<double> supply_end_s, FluxResult& r) {
    const auto& t = rec.t;
    const auto& mf = rec.mf;
    const std::size_t n = rec.n;
    std::vector<double> tail(mf.end() - 5, mf.end());
    r.discharged_kg = median(tail) - r.m_open_kg;
    std::vector<std::size_t> progress{i_open};
    for (std::size_t i = i_open + 1; i < n; ++i)
        if (mf[i] > mf[progress.back()] + thr) progress.push_back(i);
    const std::size_t i_last = progress.back();
    double span = t[i_last] - t[i_open];
    double q_mean = span > 0 ? (mf[i_last] - r.m_open_kg) / span : 0;
    double min_gap = std::max(cfg.clog_min_s, q_mean > 0 ? 5.0 * thr / q_mean : cfg.clog_min_s);
    for (std::size_t k = 1; k < progress.size(); ++k) {
        const std::size_t a = progress[k - 1], b = progress[k];
        double gap = t[b] - t[a];
        if (gap < min_gap) continue;
        // A hole in the record (a reconnect) is not a clog when the mass kept rising across it
        // at the mean rate: the samples just were not there.
        double hole = 0;
        for (std::size_t i = a + 1; i <= b; ++i) hole = std::max(hole, t[i] - t[i - 1]);
        bool rose_across = mf[b] - mf[a] >= 0.5 * q_mean * gap;
        if (hole >= 0.5 * gap && rose_across) continue;
        r.clogs.push_back({t[a], gap});
    }
    if (t[n - 1] - t[i_last] >= min_gap) r.t_end_s = t[i_last];
    // A flow that ends before the record does: clogged under 90 % of a known fill, drained at or
    // above it, ended when no fill is known. Unless the end is the end of a simulated supply:
    // a DEM run stops after its discharge time, which is the record's end, not the flow's.
    r.flow_ended =
        r.t_end_s && !(supply_end_s && *r.t_end_s >= *supply_end_s - supply_end_margin_s);
    if (r.flow_ended)
        r.flow_end = !fill_kg                           ? FlowEnd::ended
                     : r.discharged_kg < 0.9 * *fill_kg ? FlowEnd::clogged
                                                        : FlowEnd::drained;
    // A clog that never cleared names the flow; else a stop it resumed from, wherever it lies
    // (the window may well miss it); else how it ended.
    switch (r.flow_end) {
        case FlowEnd::clogged:
            r.classification = FlowClass::clogged;
            break;
        case FlowEnd::running:
            r.classification = r.clogs.empty() ? FlowClass::steady : FlowClass::intermittent;
            break;
        case FlowEnd::drained:
            r.classification = r.clogs.empty() ? FlowClass::drained : FlowClass::intermittent;
            break;
        case FlowEnd::ended:
            r.classification = r.clogs.empty() ? FlowClass::ended : FlowClass::intermittent;
            break;
    }
}

// The samples of a window, [i0, i1).
struct Span {
    std::size_t i0 = 0;
    std::size_t i1 = 0;
};

// The mass window. Bounds by time, where a line through the rough window crosses the mass
// bounds: taking the first noisy sample past each bound would select on the noise and bias the
// slope. (Not across a stop: a line through a window with a stop in it crosses the bounds late,
// and the window would end past them. The first samples past the bounds then.)
Span mass_window(const Record& rec, std::size_t i_open, const WindowConfig& cfg,
                 const FluxResult& r) {
    const auto& t = rec.t;
    const auto& mf = rec.mf;
    const std::size_t n = rec.n;
    std::size_t i0 = n, i1 = n;
    for (std::size_t i = i_open; i < n; ++i) {
        double dm = mf[i] - r.m_open_kg;
        if (i0 == n && dm >= cfg.m_lo_kg) i0 = i;
        if (dm > cfg.m_hi_kg) {
            i1 = i;
            break;
        }
    }
    const double ta0 = i0 < n ? t[i0] : t[n - 1], tb0 = i1 < n ? t[i1] : t[n - 1];
    const bool stop_inside = std::any_of(r.clogs.begin(), r.clogs.end(), [&](const Clog& c) {
        return c.t_s + c.duration_s > ta0 && c.t_s < tb0;
    });
    auto rough = fit_line(t, rec.m, i0, std::min(i1 + 1, n));
    if (!stop_inside && rough.n >= 3 && rough.slope > 0) {
        double ta = (r.m_open_kg + cfg.m_lo_kg - rough.intercept) / rough.slope;
        double tb = (r.m_open_kg + cfg.m_hi_kg - rough.intercept) / rough.slope;
        i0 = first_at_or_after(t, ta);
        i1 = first_at_or_after(t, tb);
    }
    return {i0, i1};
}

// The longest stretch between the opening transient (`skip` after the opening and after each
// stop), the stops and the end of flow, less the last tenth before the end (the final
// transient).
Span steady_stretch(const Record& rec, const FluxResult& r, double flow_end_t, double skip) {
    std::vector<std::pair<double, double>> stretches;
    double from = r.t_open_s + skip;
    for (const auto& c : r.clogs) {
        stretches.emplace_back(from, c.t_s);
        from = c.t_s + c.duration_s + skip;
    }
    double last = r.t_end_s ? flow_end_t - 0.1 * (flow_end_t - from) : flow_end_t;
    stretches.emplace_back(from, last);
    auto best = std::max_element(stretches.begin(), stretches.end(), [](auto a, auto b) {
        return a.second - a.first < b.second - b.first;
    });
    return {first_at_or_after(rec.t, best->first),
            first_at_or_after(rec.t, best->second + time_slack_s)};
}

// A fast flow's steady stretch: the longest run of samples whose local slope is within
// short_flow_steady of the flow's median slope. The onset, the balance's filter settling and the
// end rounded off by it are not steady, however long they take; a fixed skip (a whole second)
// would leave nothing of a 1.5 s flow. Nothing when no sample is steady.
std::optional<Span> short_flow_stretch(const Record& rec, std::size_t i_open, double flow_end_t) {
    const auto& t = rec.t;
    const auto& mf = rec.mf;
    const std::size_t n = rec.n;
    const std::size_t f1 = std::min(n - 1, first_at_or_after(t, flow_end_t + time_slack_s));
    std::vector<double> slope(n, 0.0);
    std::vector<double> slopes;
    for (std::size_t i = i_open + 1; i + 1 <= f1 && i + 1 < n; ++i) {
        const double dt = t[i + 1] - t[i - 1];
        if (dt > 0) slope[i] = (mf[i + 1] - mf[i - 1]) / dt, slopes.push_back(slope[i]);
    }
    const double typical = median(slopes);
    std::size_t a = n, b = n, run0 = n;
    for (std::size_t i = i_open + 1; i <= f1 + 1 && i <= n; ++i) {
        const bool steady = i < f1 && i + 1 < n && typical > 0 &&
                            std::abs(slope[i] - typical) <= short_flow_steady * typical;
        if (steady && run0 == n) run0 = i;
        if (!steady && run0 != n) {
            if (a == n || i - run0 > b - a) a = run0, b = i;
            run0 = n;
        }
    }
    if (a < n && b > a) return Span{a, b};
    return std::nullopt;
}

// The rule and its window: the mass window when the flow passed its upper bound, else the time
// window when the flow lasted past it, else the longest steady stretch. A fast flow's mass
// window of fewer than 10 samples gives way to its steady stretch when that is longer
// (short_flow): at 4 kg/s and 10 Hz the 1.5 kg of the mass window pass in four samples.
Span choose_window(const Record& rec, std::size_t i_open, const WindowConfig& cfg, FluxResult& r) {
    const auto& t = rec.t;
    const std::size_t n = rec.n;
    const double flow_end_t = r.t_end_s.value_or(t[n - 1]);
    Span w{n, n};
    if (r.discharged_kg >= cfg.m_hi_kg) {
        r.rule = WindowRule::mass;
        w = mass_window(rec, i_open, cfg, r);
    } else if (flow_end_t >= r.t_open_s + cfg.t_delay_s + cfg.t_len_s - time_slack_s) {
        r.rule = WindowRule::time;
        w.i0 = first_at_or_after(t, r.t_open_s + cfg.t_delay_s - time_slack_s);
        w.i1 = first_at_or_after(t, r.t_open_s + cfg.t_delay_s + cfg.t_len_s + time_slack_s);
    } else {
        r.rule = WindowRule::steady_stretch;
    }
    if (r.rule == WindowRule::steady_stretch) {
        w = steady_stretch(rec, r, flow_end_t, cfg.onset_skip_s);
        r.message =
            "neither the mass nor the time window fits this record: used the longest "
            "steady stretch after the opening";
    } else if (r.rule == WindowRule::mass && (w.i0 >= n || w.i1 <= w.i0 || w.i1 - w.i0 < 10)) {
        const std::size_t had = w.i0 < n && w.i1 > w.i0 ? w.i1 - w.i0 : 0;
        const auto stretch = short_flow_stretch(rec, i_open, flow_end_t);
        if (stretch && stretch->i1 - stretch->i0 > had) {
            r.flags.emplace_back("short_flow");
            r.message = fmt::format(
                "short_flow: the flow lasted {:.2f} s and its mass window held {} sample{}: used "
                "its steady stretch of {} samples instead, whose interval is from those few",
                flow_end_t - r.t_open_s, had, had == 1 ? "" : "s", stretch->i1 - stretch->i0);
            r.rule = WindowRule::steady_stretch;
            w = *stretch;
        }
    }
    return w;
}

// The window's flowing samples: a stop inside it is left out, from a little before it (the
// impact force fades as the stream stops) to onset_skip_s after the flow resumed. Each sample's
// segment counts the stops before it.
struct Flowing {
    std::vector<double> t, m;
    std::vector<int> seg;
    int segments = 0;
    std::vector<std::pair<double, double>> gaps;
};

Flowing flowing_samples(const Record& rec, Span w, const std::vector<Clog>& clogs,
                        double onset_skip_s) {
    const auto& t = rec.t;
    Flowing f;
    const double t_first = t[w.i0], t_last = t[w.i1 - 1];
    for (const auto& c : clogs)
        if (c.t_s + c.duration_s > t_first && c.t_s < t_last)
            f.gaps.emplace_back(c.t_s - stop_margin_s, c.t_s + c.duration_s + onset_skip_s);
    for (std::size_t i = w.i0; i < w.i1; ++i) {
        int k = 0;
        bool stopped = false;
        for (const auto& g : f.gaps) {
            if (t[i] > g.first && t[i] < g.second) stopped = true;
            if (t[i] >= g.second) ++k;
        }
        if (stopped) continue;
        f.t.push_back(t[i]), f.m.push_back(rec.m[i]), f.seg.push_back(k);
    }
    f.segments = f.seg.empty() ? 0 : f.seg.back() + 1;
    return f;
}

// One slope over the segments with an intercept each: each segment's samples about its own
// means (a segment of fewer than 3 samples says nothing of the slope: dropped). `keep` is each
// centred sample's index in the samples given.
struct Centred {
    std::vector<double> t, m;
    std::vector<int> keep;
};

Centred centre_segments(const std::vector<double>& tt, const std::vector<double>& mm,
                        const std::vector<int>& sg, int segments) {
    Centred c;
    for (int k = 0; k < segments; ++k) {
        double st = 0, sm = 0;
        std::vector<std::size_t> idx;
        for (std::size_t i = 0; i < tt.size(); ++i)
            if (sg[i] == k) idx.push_back(i), st += tt[i], sm += mm[i];
        if (idx.size() < 3) continue;
        st /= static_cast<double>(idx.size()), sm /= static_cast<double>(idx.size());
        for (auto i : idx)
            c.t.push_back(tt[i] - st), c.m.push_back(mm[i] - sm),
                c.keep.push_back(static_cast<int>(i));
    }
    return c;
}

// The fit of the flowing samples: once, then again without the gross outliers (spikes) of the
// first. `t`, `m` and `seg` are the samples kept.
struct WindowFit {
    std::vector<double> t, m;
    std::vector<int> seg;
    Centred centred;
    LinearFit line;
    std::size_t outliers = 0;
};

// Nothing when fewer than 5 flowing samples are left in segments of 3 or more.
std::optional<WindowFit> fit_window(const Flowing& f, double thr) {
    auto first = centre_segments(f.t, f.m, f.seg, f.segments);
    if (first.t.size() < 5) return std::nullopt;
    auto line = fit_line(first.t, first.m, 0, first.t.size());
    std::vector<double> res;
    for (std::size_t i = 0; i < first.t.size(); ++i)
        res.push_back(std::abs(first.m[i] - (line.intercept + line.slope * first.t[i])));
    double cut = std::max(8.0 * 1.4826 * median(res), 5.0 * thr);
    WindowFit w;
    for (std::size_t i = 0; i < first.t.size(); ++i) {
        const auto j = static_cast<std::size_t>(first.keep[i]);
        if (res[i] <= cut) w.t.push_back(f.t[j]), w.m.push_back(f.m[j]), w.seg.push_back(f.seg[j]);
    }
    w.outliers = first.t.size() - w.t.size();
    w.centred = centre_segments(w.t, w.m, w.seg, f.segments);
    w.line = fit_line(w.centred.t, w.centred.m, 0, w.centred.t.size());
    return w;
}

// Each flowing segment's span and intercept on the common slope.
std::vector<FluxResult::Segment> segment_lines(const WindowFit& w, int segments) {
    std::vector<FluxResult::Segment> out;
    for (int k = 0; k < segments; ++k) {
        double st = 0, sm = 0, lo = 0, hi = 0;
        int c = 0;
        for (std::size_t i = 0; i < w.t.size(); ++i)
            if (w.seg[i] == k) {
                if (c == 0) lo = w.t[i];
                hi = w.t[i], st += w.t[i], sm += w.m[i], ++c;
            }
        if (c < 3) continue;  // (dropped from the fit too: see centre_segments())
        out.push_back({lo, hi, sm / c - w.line.slope * st / c});
    }
    return out;
}

// Curvature of the flowing parts joined end to end (each stop's time taken out, each segment
// moved onto the line of the first): 0 for a flux that did not change.
double joined_curvature(const WindowFit& w) {
    std::vector<double> tj, mj;
    double cut_s = 0;
    int last_k = w.seg.empty() ? 0 : w.seg.front();
    double last_t = w.t.empty() ? 0 : w.t.front();
    for (std::size_t i = 0; i < w.t.size(); ++i) {
        if (w.seg[i] != last_k) cut_s += w.t[i] - last_t, last_k = w.seg[i];
        last_t = w.t[i];
        tj.push_back(w.t[i] - cut_s);
    }
    const auto& c = w.centred;
    for (std::size_t i = 0; i < c.t.size(); ++i)
        mj.push_back(c.m[i] + w.line.slope * (tj[i] - c.t[i]));
    return curvature(tj, mj, 0, tj.size());
}

// The fit's numbers into the result.
void store_fit(const Flowing& f, const WindowFit& w, FluxResult& r) {
    r.Q_kg_s = w.line.slope;
    r.r2 = w.line.r2;
    r.n = w.centred.t.size();
    r.outliers_removed = w.outliers;
    r.t0_s = w.t.front();
    r.t1_s = w.t.back();
    r.m0_kg = w.m.front() - r.m_open_kg;
    r.m1_kg = w.m.back() - r.m_open_kg;
    r.window_gaps = f.gaps;
    r.stops_in_window = static_cast<int>(f.gaps.size());
    r.segments = segment_lines(w, f.segments);
    // The mean flux over the window, the stops in it included.
    r.Q_with_stops_kg_s = r.t1_s > r.t0_s ? (w.m.back() - w.m.front()) / (r.t1_s - r.t0_s) : 0.0;
    r.curvature = joined_curvature(w);
    r.window_basis = r.stops_in_window > 0                  ? "flowing parts"
                     : r.rule == WindowRule::steady_stretch ? "steady stretch"
                                                            : "whole window";
    r.window_closed_before_end = !r.t_end_s || r.t1_s <= *r.t_end_s;
}

// What the result says in words: the stops left out of the window, then each flag.
void say_flags(int segments, FluxResult& r) {
    if (r.stops_in_window > 0) {
        if (!r.message.empty()) r.message += "; ";
        r.message += fmt::format(
            "{} stop{} inside the window left out: Q is the flux of the flowing parts ({} "
            "segments); {} kg/s over the window with the stops",
            r.stops_in_window, r.stops_in_window == 1 ? "" : "s", segments, r.Q_with_stops_kg_s);
    }
    for (const auto& f : r.flags) {
        if (f == "short_flow") continue;  // said where the window was chosen
        if (!r.message.empty()) r.message += "; ";
        if (f == "curved_window")
            r.message += fmt::format(
                "curved_window: the slope changes by {:.0f} % across the window, which is not a "
                "line",
                100 * std::abs(r.curvature));
        else
            r.message += fmt::format(
                "{}: the interval is less certain than it looks ({:.1f} degrees of freedom, rho "
                "{:.3f})",
                f, r.dof, r.rho);
    }
}

}  // namespace

FluxResult analyse_flux(const std::vector<double>& t, const std::vector<double>& m,
                        std::optional<double> marked_open_s, const WindowConfig& cfg,
                        std::optional<double> fill_kg, std::optional<double> supply_end_s) {
    cfg.validate();
    FluxResult r;
    const std::size_t n = std::min(t.size(), m.size());
    r.message = refusal(t, m, n);
    if (!r.message.empty()) return r;
    const Record rec{t, m, n, median3(m)};
    const Noise noise = reading_noise(rec, marked_open_s);

    const std::size_t i_open = find_opening(rec, noise, marked_open_s, r);
    if (i_open >= n) {
        r.ok = true;
        r.classification = FlowClass::no_flow;
        r.message = "the mass never rose above the noise: no flow";
        return r;
    }
    find_stops(rec, noise.thr, i_open, cfg, fill_kg, supply_end_s, r);

    // At least 5 samples: a flux of 3 kg/s crosses the 1.5 kg of the mass window in half a
    // second at 10 Hz. Fewer than 10 are fitted but said.
    const Span w = choose_window(rec, i_open, cfg, r);
    if (w.i0 >= n || w.i1 <= w.i0 || w.i1 - w.i0 < 5) {
        r.message = fmt::format("no window with at least 5 samples (rule {})", to_string(r.rule));
        return r;
    }
    if (w.i1 - w.i0 < 10)
        r.message += fmt::format(
            "{}only {} samples in the {} window: the balance's rate is low for this flux",
            r.message.empty() ? "" : "; ", w.i1 - w.i0, to_string(r.rule));

    const Flowing flowing = flowing_samples(rec, w, r.clogs, cfg.onset_skip_s);
    const auto fit = fit_window(flowing, noise.thr);
    if (!fit) {
        r.message =
            fmt::format("no window with at least 5 flowing samples (rule {})", to_string(r.rule));
        return r;
    }
    store_fit(flowing, *fit, r);
    slope_uncertainty(fit->centred.t, fit->centred.m, r);
    if (std::abs(r.curvature) > curvature_flag) r.flags.emplace_back("curved_window");
    say_flags(flowing.segments, r);
    r.ok = true;
    return r;
}

}  // namespace siloflux::analysis
