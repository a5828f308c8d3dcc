#include "analysis/tare.hpp"

#include "analysis/flux_fit.hpp"  // median

#include <algorithm>
#include <cmath>

namespace siloflux::analysis {

double reading_noise(const std::vector<double>& m, double floor) {
    std::vector<double> d2;
    for (std::size_t i = 2; i < m.size(); ++i)
        d2.push_back(std::abs(m[i] - 2 * m[i - 1] + m[i - 2]));
    // For independent normal noise of σ, a second difference has σ√6; its median absolute
    // value is 0.6745 of that.
    const double sigma = median(d2) * 1.4826 / std::sqrt(6.0);
    return std::max(sigma, floor);
}

bool is_tare_step(double before, double after, double sigma) {
    return before > 10 * sigma && before - after > 10 * sigma && after < 0.2 * before;
}

std::vector<TareStep> find_tare_steps(const std::vector<double>& t, const std::vector<double>& m,
                                      double floor) {
    std::vector<TareStep> steps;
    if (m.size() < 3 || t.size() != m.size()) return steps;
    // The noise away from the steps themselves: a step enters a handful of second differences
    // of thousands, which the median does not see.
    const double sigma = reading_noise(m, floor);
    for (std::size_t i = 1; i < m.size(); ++i) {
        if (!is_tare_step(m[i - 1], m[i], sigma)) continue;
        // The local slope: the median of the differences over five intervals on each side,
        // the step's own left out.
        std::vector<double> slopes;
        for (std::size_t k = i >= 6 ? i - 5 : 1; k < i; ++k)
            if (t[k] > t[k - 1]) slopes.push_back((m[k] - m[k - 1]) / (t[k] - t[k - 1]));
        for (std::size_t k = i + 1; k < std::min(m.size(), i + 6); ++k)
            if (t[k] > t[k - 1]) slopes.push_back((m[k] - m[k - 1]) / (t[k] - t[k - 1]));
        const double slope = median(slopes);
        TareStep s;
        s.index = i;
        s.t_s = t[i];
        s.before = m[i - 1];
        s.after = m[i];
        s.offset = m[i - 1] + slope * (t[i] - t[i - 1]) - m[i];
        steps.push_back(s);
    }
    return steps;
}

std::vector<double> stitch_tares(std::vector<double> m, const std::vector<TareStep>& steps) {
    double shift = 0;
    std::size_t next = 0;
    for (std::size_t i = 0; i < m.size(); ++i) {
        while (next < steps.size() && steps[next].index == i) shift += steps[next++].offset;
        m[i] += shift;
    }
    return m;
}

}  // namespace siloflux::analysis
