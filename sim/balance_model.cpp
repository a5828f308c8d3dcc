#include "sim/balance_model.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "core/range.hpp"

namespace siloflux::sim {

void BalanceModelConfig::validate() const {
    using E = std::invalid_argument;
    Range::below(0, 10, "m").require<E>("drop height", drop_height_m);
    Range::below(0, 20, "m/s").require<E>("exit velocity", exit_velocity_m_s);
    Range::below(0, 10, "s").require<E>("filter time constant", filter_tau_s);
    Range::open(0, 5, "s").require<E>("impact window", impact_window_s);
    Range::below(0, 600, "s").require<E>("opening time", open_at_s);
    if (!(g > 0)) throw std::invalid_argument("g must be > 0");
}

double BalanceModelConfig::fall_time_s() const {
    double u = exit_velocity_m_s;
    return (-u + std::sqrt(u * u + 2 * g * drop_height_m)) / g;
}

double BalanceModelConfig::impact_velocity_m_s() const {
    return std::sqrt(exit_velocity_m_s * exit_velocity_m_s + 2 * g * drop_height_m);
}

double SampledSignal::at(double t) const {
    if (v.empty()) return 0.0;
    double x = (t - t0) / dt;
    if (x <= 0) return v.front();
    auto i = static_cast<std::size_t>(x);
    if (i + 1 >= v.size()) return v.back();
    double f = x - static_cast<double>(i);
    return v[i] + f * (v[i + 1] - v[i]);
}

SampledSignal balance_signal(const std::vector<double>& t, const std::vector<double>& M,
                             const BalanceModelConfig& c, double grid_dt) {
    c.validate();
    if (t.size() != M.size() || t.size() < 2)
        throw std::invalid_argument("the mass record needs at least 2 samples");
    const double t_fall = c.fall_time_s(), v_imp = c.impact_velocity_m_s();
    auto landed = [&](double tb) {              // kg in the container at balance time tb
        double ts = tb - c.open_at_s - t_fall;  // when it left the silo
        if (ts <= t.front()) return 0.0;
        if (ts >= t.back()) return M.back();
        auto it = std::upper_bound(t.begin(), t.end(), ts);
        std::size_t k = static_cast<std::size_t>(it - t.begin());
        double f = (ts - t[k - 1]) / (t[k] - t[k - 1]);
        return M[k - 1] + f * (M[k] - M[k - 1]);
    };
    SampledSignal s;
    s.t0 = 0;
    s.dt = grid_dt;
    const double t_end = c.open_at_s + t_fall + t.back() + 5 * c.filter_tau_s + 1.0;
    const auto n = static_cast<std::size_t>(std::ceil(t_end / grid_dt)) + 1;
    s.v.resize(n);
    double filt = 0;
    const double a = c.filter_tau_s > 0 ? grid_dt / (c.filter_tau_s + grid_dt) : 1.0;
    const double w = c.impact_window_s;
    for (std::size_t k = 0; k < n; ++k) {
        double tb = static_cast<double>(k) * grid_dt;
        double m = landed(tb);
        double q = (landed(tb) - landed(tb - w)) / w;  // the stream arriving now, kg/s
        double raw = m + q * v_imp / c.g;              // weight plus the stream's impact force
        filt += a * (raw - filt);
        s.v[k] = 1000.0 * filt;  // grams
    }
    return s;
}

}  // namespace siloflux::sim
