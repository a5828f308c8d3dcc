#include "analysis/sample_clock.hpp"

#include <fmt/format.h>

#include <boost/math/distributions/students_t.hpp>

#include <algorithm>
#include <cmath>

#include "analysis/flux_fit.hpp"

namespace siloflux::analysis {

namespace {

// One period over all segments, an intercept each: the line of stamp on slot within each
// segment about its own means (the slope's interval on the centred values). `use` leaves
// samples out.
SlopeInterval common_period(const std::vector<double>& k, const std::vector<double>& t,
                            const std::vector<int>& seg, int segments,
                            const std::vector<bool>& use) {
    std::vector<double> kd, td;
    for (int s = 0; s < segments; ++s) {
        double sk = 0, st = 0;
        std::size_t c = 0;
        for (std::size_t i = 0; i < t.size(); ++i)
            if (seg[i] == s && use[i]) sk += k[i], st += t[i], ++c;
        if (c < 2) continue;
        sk /= static_cast<double>(c), st /= static_cast<double>(c);
        for (std::size_t i = 0; i < t.size(); ++i)
            if (seg[i] == s && use[i]) kd.push_back(k[i] - sk), td.push_back(t[i] - st);
    }
    if (kd.size() < 3) return {};
    return slope_interval(kd, td);
}

}  // namespace

SampleClock balance_clock(const std::vector<double>& t) {
    SampleClock c;
    c.t_s = t;
    const std::size_t n = t.size();
    if (n < 20) {
        c.note =
            fmt::format("host time stamps: {} samples are too few to fit the balance's clock", n);
        return c;
    }
    std::vector<double> gaps;
    for (std::size_t i = 1; i < n; ++i)
        if (t[i] > t[i - 1]) gaps.push_back(t[i] - t[i - 1]);
    const double p0 = median(gaps);
    if (!(p0 > 0)) {
        c.note = "host time stamps: the stamps do not advance";
        return c;
    }
    // Lateness in slots against the median period; a stamp is late, never early, so the least
    // lateness of the samples still to come is the stream's own offset. It steps up by a whole
    // slot where a line never came, and by a fraction where the stream restarted on a new phase.
    std::vector<double> late(n), floor(n);
    for (std::size_t i = 0; i < n; ++i) late[i] = (t[i] - t[0]) / p0 - static_cast<double>(i);
    floor[n - 1] = late[n - 1];
    for (std::size_t i = n - 1; i-- > 0;) floor[i] = std::min(late[i], floor[i + 1]);
    std::vector<double> k(n);
    std::vector<int> seg(n, 0);
    double extra = 0;
    int s = 0;
    // A step in the record's tail of bunched lines (the host paused near the end, and the record
    // ended before it caught up), or in its last three lines (too few to tell), is lateness, not
    // a missed line or a restart: a restarted stream comes at its cadence.
    std::size_t tail = n - 1;
    while (tail > 0 && t[tail] - t[tail - 1] < 0.5 * p0) --tail;
    for (std::size_t i = 1; i < n; ++i) {
        double step = floor[i] - floor[i - 1];
        if (step > 0.25 && (i >= tail || i + 3 >= n)) step = 0;
        const double whole = std::round(step);
        if (std::abs(step - whole) > 0.25)
            ++s;  // a new phase: the stream restarted
        else if (whole > 0)
            c.missed += static_cast<std::size_t>(whole);
        extra += whole;
        k[i] = static_cast<double>(i) + extra;
        seg[i] = s;
    }
    c.segments = s + 1;
    // The period, then again without the late bursts (residuals far above the typical ones).
    std::vector<bool> use(n, true);
    auto fit = common_period(k, t, seg, c.segments, use);
    double p = fit.fit.slope;
    auto residuals = [&](double period, std::vector<double>& a) {
        // Each segment's offset: the median of stamp - period * slot (the late ones are few).
        a.assign(static_cast<std::size_t>(c.segments), 0.0);
        for (int q = 0; q < c.segments; ++q) {
            std::vector<double> v;
            for (std::size_t i = 0; i < n; ++i)
                if (seg[i] == q && use[i]) v.push_back(t[i] - period * k[i]);
            if (v.empty())
                for (std::size_t i = 0; i < n; ++i)
                    if (seg[i] == q) v.push_back(t[i] - period * k[i]);
            a[static_cast<std::size_t>(q)] = median(v);
        }
        std::vector<double> r(n);
        for (std::size_t i = 0; i < n; ++i)
            r[i] = t[i] - (a[static_cast<std::size_t>(seg[i])] + period * k[i]);
        return r;
    };
    std::vector<double> a;
    auto r = residuals(p, a);
    {
        std::vector<double> dev;
        for (double x : r) dev.push_back(std::abs(x));
        const double cut = std::max(5.0 * 1.4826 * median(dev), 0.02 * p0);
        for (std::size_t i = 0; i < n; ++i) use[i] = std::abs(r[i]) <= cut;
        auto fit2 = common_period(k, t, seg, c.segments, use);
        if (fit2.fit.slope > 0) fit = fit2, p = fit2.fit.slope;
        r = residuals(p, a);
    }
    double ss = 0, worst = 0, ss_kept = 0;
    std::size_t kept = 0;
    for (std::size_t i = 0; i < n; ++i) {
        ss += r[i] * r[i], worst = std::max(worst, std::abs(r[i]));
        if (use[i]) ss_kept += r[i] * r[i], ++kept;
    }
    const double rms = std::sqrt(ss / static_cast<double>(n));
    // The cadence test leaves the late bursts out: a pause of the host is not an irregular
    // stream. Most lines must lie on the cadence.
    const double rms_kept = kept ? std::sqrt(ss_kept / static_cast<double>(kept)) : rms;
    if (!(p > 0) || std::abs(p - p0) > 0.05 * p0 || rms_kept > 0.3 * p0 || 4 * kept < 3 * n) {
        c.note = fmt::format(
            "host time stamps: they follow no one cadence (median interval {:.4g} s, fitted "
            "{:.4g} s, {} of {} lines within {:.3g} s of it)",
            p0, p, kept, n, rms_kept);
        return c;
    }
    std::vector<double> fitted(n);
    for (std::size_t i = 0; i < n; ++i) fitted[i] = a[static_cast<std::size_t>(seg[i])] + p * k[i];
    if (!std::is_sorted(fitted.begin(), fitted.end())) {
        c.note = "host time stamps: the balance's clock would put lines out of order at a restart";
        return c;
    }
    c.used = true;
    c.t_s = std::move(fitted);
    c.period_s = p;
    c.period_se_s = fit.se;
    c.period_dof = fit.dof;
    c.jitter_rms_s = rms;
    c.jitter_max_s = worst;
    c.note = fmt::format(
        "the balance's clock: a line every {:.5g} s ({} segment{}, {} missed line{}); the host's "
        "stamps were {:.1f} ms off it (rms), at most {:.0f} ms",
        p, c.segments, c.segments == 1 ? "" : "s", c.missed, c.missed == 1 ? "" : "s", 1e3 * rms,
        1e3 * worst);
    return c;
}

void carry_clock_error(FluxResult& r, const SampleClock& c) {
    if (!c.used || !r.ok || r.classification == FlowClass::no_flow || !(c.period_s > 0) ||
        !(c.period_se_s > 0) || !(r.Q_se_kg_s > 0))
        return;
    const double se_q = r.Q_se_kg_s, se_c = std::abs(r.Q_kg_s) * c.period_se_s / c.period_s;
    const double se = std::hypot(se_q, se_c);
    const double dof_c = std::max(c.period_dof, dof_min);
    const double dof = std::max(std::pow(se, 4) / (std::pow(se_q, 4) / std::max(r.dof, dof_min) +
                                                   std::pow(se_c, 4) / dof_c),
                                dof_min);
    r.Q_se_kg_s = se;
    r.dof = dof;
    r.Q_ci95_kg_s = boost::math::quantile(boost::math::students_t(dof), 0.975) * se;
    r.se_method += fmt::format("; with the balance clock's period (±{:.2g} ppm)",
                               1e6 * c.period_se_s / c.period_s);
}

}  // namespace siloflux::analysis
