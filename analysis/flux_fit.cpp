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
        case WindowRule::mass: return "mass";
        case WindowRule::time: return "time";
        case WindowRule::steady_stretch: return "steady-stretch";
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
                   double k) { return a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g); };
    double D = det3(s[0], s[1], s[2], s[1], s[2], s[3], s[2], s[3], s[4]);
    if (std::abs(D) < 1e-300) return 0;
    double Db = det3(s[0], r[0], s[2], s[1], r[1], s[3], s[2], r[2], s[4]);
    double Dc = det3(s[0], s[1], r[0], s[1], s[2], r[1], s[2], s[3], r[2]);
    double b = Db / D, c = Dc / D;
    if (b == 0) return 0;
    return 2.0 * c * (t[i1 - 1] - t[i0]) / b;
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
    for (std::size_t i = 1; i < n; ++i) {
        if (!(t[i] > t[i - 1])) {
            r.message = fmt::format("sample times are not increasing at sample {}", i);
            return r;
        }
    }
    for (std::size_t i = 0; i < n; ++i) {
        if (!std::isfinite(m[i]) || !std::isfinite(t[i])) {
            r.message = fmt::format("sample {} is not a finite number", i);
            return r;
        }
    }
    const auto mf = median3(m);

    // Noise of the reading, from the first differences of the quiet start (robust: MAD).
    std::size_t quiet_end = marked_open_s ? first_at_or_after(t, *marked_open_s)
                                          : first_at_or_after(t, t[0] + 1.0);
    quiet_end = std::clamp<std::size_t>(quiet_end, std::min<std::size_t>(5, n), n);
    std::vector<double> d;
    for (std::size_t i = 1; i < quiet_end; ++i) d.push_back(std::abs(m[i] - m[i - 1]));
    double sigma = 1.4826 * median(d) / std::sqrt(2.0);
    const double thr = std::max(6.0 * sigma, 0.5e-3);  // 0.5 g: 50 steps of the 0.01 g display

    // The opening: the operator's mark, else the first sample of a sustained rise.
    std::vector<double> base(mf.begin(), mf.begin() + static_cast<std::ptrdiff_t>(std::max<std::size_t>(quiet_end, 1)));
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
            if (mf[i] - baseline > thr && mf[i + 1] - baseline > thr && mf[i + 2] - baseline > thr) {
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

    // End of flow: where the final plateau was reached, if it lasted at least clog_min_s.
    std::vector<double> tail(mf.end() - 5, mf.end());
    const double m_final = median(tail);
    r.discharged_kg = m_final - r.m_open_kg;
    std::size_t i_end = n - 1;
    for (std::size_t i = i_open; i < n; ++i)
        if (mf[i] >= m_final - thr) {
            i_end = i;
            break;
        }
    if (t[n - 1] - t[i_end] >= cfg.clog_min_s) r.t_end_s = t[i_end];

    // Stops during the flow: no rise of `thr` for at least clog_min_s (and for at least the
    // time the mean flux needs to rise by thr, so that a slow steady flow is not a clog).
    double span = t[i_end] - t[i_open];
    double q_mean = span > 0 ? (mf[i_end] - r.m_open_kg) / span : 0;
    double min_gap = std::max(cfg.clog_min_s, q_mean > 0 ? 5.0 * thr / q_mean : cfg.clog_min_s);
    double level = mf[i_open], last_t = t[i_open];
    for (std::size_t i = i_open + 1; i <= i_end; ++i) {
        if (mf[i] > level + thr) {
            if (t[i] - last_t >= min_gap) r.clogs.push_back({last_t, t[i] - last_t});
            level = mf[i];
            last_t = t[i];
        }
    }
    bool stopped_for_good = r.t_end_s && fill_kg && r.discharged_kg < 0.9 * *fill_kg;
    r.classification = stopped_for_good ? "clogged" : r.clogs.empty() ? "steady" : "intermittent";

    // The window.
    std::size_t i0 = n, i1 = n;
    const double flow_end_t = r.t_end_s.value_or(t[n - 1]);
    if (r.discharged_kg >= cfg.m_hi_kg) {
        r.rule = WindowRule::mass;
        for (std::size_t i = i_open; i < n; ++i) {
            double dm = m[i] - r.m_open_kg;
            if (i0 == n && dm >= cfg.m_lo_kg) i0 = i;
            if (dm > cfg.m_hi_kg) {
                i1 = i;
                break;
            }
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
        r.message = "neither the mass nor the time window fits this record: used the longest "
                    "steady stretch after the opening";
    }
    if (i0 >= n || i1 <= i0 || i1 - i0 < 10) {
        r.message = fmt::format("no window with at least 10 samples (rule {})", to_string(r.rule));
        return r;
    }

    // Fit, drop gross outliers (spikes) once, fit again.
    std::vector<double> tw(t.begin() + static_cast<std::ptrdiff_t>(i0), t.begin() + static_cast<std::ptrdiff_t>(i1));
    std::vector<double> mw(m.begin() + static_cast<std::ptrdiff_t>(i0), m.begin() + static_cast<std::ptrdiff_t>(i1));
    auto fit = fit_line(tw, mw, 0, tw.size());
    std::vector<double> res;
    for (std::size_t i = 0; i < tw.size(); ++i) res.push_back(std::abs(mw[i] - (fit.intercept + fit.slope * tw[i])));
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

    // Standard error. The balance's filter correlates neighbouring residuals, so the plain OLS
    // error is too small. Newey-West: the OLS slope's variance with the residual
    // autocovariances up to lag L added (Bartlett weights). L covers the residuals' correlation
    // length, read off their autocorrelation (at least 2, at most n/4).
    {
        const std::size_t N = tk.size();
        double mt = std::accumulate(tk.begin(), tk.end(), 0.0) / static_cast<double>(N);
        std::vector<double> xe(N), e(N);
        double sxx = 0;
        for (std::size_t i = 0; i < N; ++i) {
            e[i] = mk[i] - (fit.intercept + fit.slope * tk[i]);
            double x = tk[i] - mt;
            xe[i] = x * e[i];
            sxx += x * x;
        }
        double c0 = 0;
        for (double v : e) c0 += v * v;
        std::size_t L = 2;
        const std::size_t Lmax = std::max<std::size_t>(2, N / 4);
        if (c0 > 0) {
            for (std::size_t l = 1; l < Lmax; ++l) {
                double c = 0;
                for (std::size_t i = l; i < N; ++i) c += e[i] * e[i - l];
                if (c / c0 < 0.1) {
                    L = std::clamp<std::size_t>(2 * l, 2, Lmax);
                    break;
                }
                L = Lmax;
            }
        }
        double S = 0;
        for (std::size_t i = 0; i < N; ++i) S += xe[i] * xe[i];
        for (std::size_t l = 1; l <= L && l < N; ++l) {
            double w = 1.0 - static_cast<double>(l) / static_cast<double>(L + 1);
            double c = 0;
            for (std::size_t i = l; i < N; ++i) c += xe[i] * xe[i - l];
            S += 2.0 * w * c;
        }
        double dof = static_cast<double>(N) / static_cast<double>(N - 2);
        r.Q_se_kg_s = std::sqrt(std::max(S, 0.0) * dof) / sxx;
        r.se_method = fmt::format("newey-west(L={})", L);
    }
    r.ok = true;
    return r;
}

}  // namespace siloflux::analysis
