#include "analysis/flux_fit.hpp"

#include <fmt/format.h>

#include <algorithm>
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

namespace {

double median(std::vector<double> v) {
    if (v.empty()) return 0;
    auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
    std::nth_element(v.begin(), mid, v.end());
    double m = *mid;
    if (v.size() % 2 == 0) m = (m + *std::max_element(v.begin(), mid)) / 2.0;
    return m;
}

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

// Two-sided 97.5 % quantile of Student's t with nu degrees of freedom (Cornish-Fisher series
// in 1/nu; better than 1e-3 for nu >= 3, and nu is clamped there).
double t975(double nu) {
    nu = std::max(nu, 3.0);
    const double z = 1.959963985;
    const double z3 = z * z * z, z5 = z3 * z * z, z7 = z5 * z * z;
    return z + (z3 + z) / (4 * nu) + (5 * z5 + 16 * z3 + 3 * z) / (96 * nu * nu) +
           (3 * z7 + 19 * z5 + 17 * z3 - 15 * z) / (384 * nu * nu * nu);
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
// s^2 = e'e / (N - tr(Q'RQ)) is then unbiased. The 95 % half-width uses Student's t with the
// effective number of samples N (1 - rho) / (1 + rho), less 2, as degrees of freedom.
void slope_uncertainty(const std::vector<double>& t, const std::vector<double>& m,
                       const LinearFit& fit, FluxResult& r) {
    const std::size_t N = t.size();
    const double Nd = static_cast<double>(N);
    const double mt = std::accumulate(t.begin(), t.end(), 0.0) / Nd;
    std::vector<double> x(N), e(N);
    for (std::size_t i = 0; i < N; ++i) {
        x[i] = t[i] - mt;
        e[i] = m[i] - (fit.intercept + fit.slope * t[i]);
    }
    const double sxx = dot(x, x);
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
        double a, b;
        moments(rho, a, b);
        return b / a;
    };
    double lo = 0.0, hi = 0.995, rho = 0.0;
    if (rho_obs >= expected_rho(hi)) {
        rho = hi;
    } else if (rho_obs > expected_rho(lo)) {
        for (int it = 0; it < 26; ++it) {  // rho to 1.5e-8
            double mid = 0.5 * (lo + hi);
            (expected_rho(mid) < rho_obs ? lo : hi) = mid;
        }
        rho = 0.5 * (lo + hi);
    }
    double e_ee, e_eAe;
    moments(rho, e_ee, e_eAe);
    const double s2 = ee / e_ee;
    const double xRx = dot(x, ar1_times(x, rho));
    r.Q_se_kg_s = std::sqrt(std::max(s2 * xRx, 0.0)) / sxx;
    r.dof = std::max(Nd * (1.0 - rho) / (1.0 + rho) - 2.0, 1.0);
    r.Q_ci95_kg_s = t975(r.dof) * r.Q_se_kg_s;
    r.se_method = fmt::format("ols-ar1(rho={:.3f}, bias-corrected)", rho);
}

}  // namespace

FluxResult analyse_flux(const std::vector<double>& t, const std::vector<double>& m,
                        std::optional<double> marked_open_s, const WindowConfig& cfg,
                        std::optional<double> fill_kg) {
    cfg.validate();
    FluxResult r;
    const std::size_t n = std::min(t.size(), m.size());
    if (n < 10) {
        r.message = fmt::format("too few samples ({}) to analyse", n);
        return r;
    }
    // Equal times are data, not an error: lines that complete in one read (a host stalled for a
    // moment, two poll answers together) share that read's time stamp.
    for (std::size_t i = 1; i < n; ++i) {
        if (!(t[i] >= t[i - 1])) {
            r.message = fmt::format("sample times go backwards at sample {}", i);
            return r;
        }
    }
    if (!(t[n - 1] > t[0])) {
        r.message = "all samples have the same time";
        return r;
    }
    for (std::size_t i = 0; i < n; ++i) {
        if (!std::isfinite(m[i]) || !std::isfinite(t[i])) {
            r.message = fmt::format("sample {} is not a finite number", i);
            return r;
        }
    }
    const auto mf = median3(m);

    // Noise of the reading, from the first differences of the quiet start (robust: MAD).
    std::size_t quiet_end =
        marked_open_s ? first_at_or_after(t, *marked_open_s) : first_at_or_after(t, t[0] + 1.0);
    quiet_end = std::clamp<std::size_t>(quiet_end, std::min<std::size_t>(5, n), n);
    std::vector<double> d;
    for (std::size_t i = 1; i < quiet_end; ++i) d.push_back(std::abs(m[i] - m[i - 1]));
    double sigma = 1.4826 * median(d) / std::sqrt(2.0);
    const double thr = std::max(6.0 * sigma, 0.5e-3);  // 0.5 g: 50 steps of the 0.01 g display

    // The opening: the operator's mark, else the first sample of a sustained rise.
    std::vector<double> base(
        mf.begin(), mf.begin() + static_cast<std::ptrdiff_t>(std::max<std::size_t>(quiet_end, 1)));
    double baseline = median(base);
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
        for (std::size_t i = i_open; i < n; ++i) rises = rises || mf[i] - r.m_open_kg > thr;
        if (!rises) i_open = n;
    } else {
        for (std::size_t i = 1; i + 2 < n; ++i) {
            if (mf[i] - baseline > thr && mf[i + 1] - baseline > thr &&
                mf[i + 2] - baseline > thr) {
                i_open = i - 1;
                break;
            }
        }
        r.m_open_kg = baseline;
        if (i_open < n) r.t_open_s = t[i_open];
    }
    if (i_open >= n) {
        r.ok = true;
        r.classification = "no_flow";
        r.message = "the mass never rose above the noise: no flow";
        return r;
    }

    // Progress points: samples where the (spike-free) reading has risen by `thr` over the last
    // progress point. A gap between two of them of at least clog_min_s (and at least the time
    // the mean flux needs to rise by thr, so that a slow steady flow is not a clog) is a stop;
    // a record that ends in such a gap has seen the end of the flow, at the last progress point.
    // (The reading drops when the flow stops, as the stream's impact force goes; the running
    // level ignores that drop.)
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
    bool stopped_for_good = r.t_end_s && fill_kg && r.discharged_kg < 0.9 * *fill_kg;
    r.classification = stopped_for_good ? "clogged" : r.clogs.empty() ? "steady" : "intermittent";

    // The window.
    std::size_t i0 = n, i1 = n;
    const double flow_end_t = r.t_end_s.value_or(t[n - 1]);
    if (r.discharged_kg >= cfg.m_hi_kg) {
        r.rule = WindowRule::mass;
        // Bounds by time, where a line through the rough window crosses the mass bounds: taking
        // the first noisy sample past each bound would select on the noise and bias the slope.
        for (std::size_t i = i_open; i < n; ++i) {
            double dm = mf[i] - r.m_open_kg;
            if (i0 == n && dm >= cfg.m_lo_kg) i0 = i;
            if (dm > cfg.m_hi_kg) {
                i1 = i;
                break;
            }
        }
        auto rough = fit_line(t, m, i0, std::min(i1 + 1, n));
        if (rough.n >= 3 && rough.slope > 0) {
            double ta = (r.m_open_kg + cfg.m_lo_kg - rough.intercept) / rough.slope;
            double tb = (r.m_open_kg + cfg.m_hi_kg - rough.intercept) / rough.slope;
            i0 = first_at_or_after(t, ta);
            i1 = first_at_or_after(t, tb);
        }
    } else if (flow_end_t >= r.t_open_s + cfg.t_delay_s + cfg.t_len_s) {
        r.rule = WindowRule::time;
        i0 = first_at_or_after(t, r.t_open_s + cfg.t_delay_s);
        i1 = first_at_or_after(t, r.t_open_s + cfg.t_delay_s + cfg.t_len_s + 1e-9);
    } else {
        // The longest stretch between the opening transient, the stops and the end of flow.
        r.rule = WindowRule::steady_stretch;
        std::vector<std::pair<double, double>> stretches;
        double from = r.t_open_s + cfg.onset_skip_s;
        for (const auto& c : r.clogs) {
            stretches.push_back({from, c.t_s});
            from = c.t_s + c.duration_s + cfg.onset_skip_s;
        }
        // Leave out the last tenth before the end of flow: the final transient.
        double last = r.t_end_s ? flow_end_t - 0.1 * (flow_end_t - from) : flow_end_t;
        stretches.push_back({from, last});
        auto best = std::max_element(stretches.begin(), stretches.end(), [](auto a, auto b) {
            return a.second - a.first < b.second - b.first;
        });
        i0 = first_at_or_after(t, best->first);
        i1 = first_at_or_after(t, best->second + 1e-9);
        r.message =
            "neither the mass nor the time window fits this record: used the longest "
            "steady stretch after the opening";
    }
    // At least 5 samples: a flux of 3 kg/s crosses the 1.5 kg of the mass window in half a
    // second at 10 Hz. Fewer than 10 are fitted but said.
    if (i0 >= n || i1 <= i0 || i1 - i0 < 5) {
        r.message = fmt::format("no window with at least 5 samples (rule {})", to_string(r.rule));
        return r;
    }
    if (i1 - i0 < 10)
        r.message =
            fmt::format("only {} samples in the {} window: the balance's rate is low for this flux",
                        i1 - i0, to_string(r.rule));

    // Fit, drop gross outliers (spikes) once, fit again.
    std::vector<double> tw(t.begin() + static_cast<std::ptrdiff_t>(i0),
                           t.begin() + static_cast<std::ptrdiff_t>(i1));
    std::vector<double> mw(m.begin() + static_cast<std::ptrdiff_t>(i0),
                           m.begin() + static_cast<std::ptrdiff_t>(i1));
    auto fit = fit_line(tw, mw, 0, tw.size());
    std::vector<double> res;
    for (std::size_t i = 0; i < tw.size(); ++i)
        res.push_back(std::abs(mw[i] - (fit.intercept + fit.slope * tw[i])));
    double cut = std::max(8.0 * 1.4826 * median(res), 5.0 * thr);
    std::vector<double> tk, mk;
    for (std::size_t i = 0; i < tw.size(); ++i)
        if (res[i] <= cut) tk.push_back(tw[i]), mk.push_back(mw[i]);
    r.outliers_removed = tw.size() - tk.size();
    if (r.outliers_removed > 0) fit = fit_line(tk, mk, 0, tk.size());

    r.Q_kg_s = fit.slope;
    r.r2 = fit.r2;
    r.n = tk.size();
    r.t0_s = tk.front();
    r.t1_s = tk.back();
    r.m0_kg = mk.front() - r.m_open_kg;
    r.m1_kg = mk.back() - r.m_open_kg;
    r.curvature = curvature(tk, mk, 0, tk.size());

    slope_uncertainty(tk, mk, fit, r);
    r.ok = true;
    return r;
}

}  // namespace siloflux::analysis
