#include "analysis/live.hpp"

#include <fmt/format.h>

#include <cmath>

#include "analysis/flux_fit.hpp"

namespace siloflux::analysis {

void RunningFlux::add(double t_s, double m_g) {
    t_.push_back(t_s);
    m_.push_back(m_g);
    while (first_ < t_.size() && t_[first_] < t_s - window_s_) ++first_;
    // Readings that left the window are dropped now and then, not at every reading.
    if (first_ > 1024 && first_ > t_.size() / 2) {
        t_.erase(t_.begin(), t_.begin() + static_cast<std::ptrdiff_t>(first_));
        m_.erase(m_.begin(), m_.begin() + static_cast<std::ptrdiff_t>(first_));
        first_ = 0;
    }
}

std::optional<double> RunningFlux::kg_s() const {
    if (t_.size() - first_ < 5 || !(t_.back() > t_[first_])) return std::nullopt;
    return fit_line(t_, m_, first_, t_.size()).slope / 1000.0;
}

DrainDetector::Verdict DrainDetector::add(double t_s, double m_g) {
    Verdict v;
    if (!first_) first_ = m_g;
    if (m_g - *first_ >= 20.0) rose_ = true;
    if (!rose_) return v;
    if (std::abs(m_g - level_) > 0.5) {
        if (waiting_)
            v.event = {"flow_resumed", fmt::format("after {:.1f} s stopped at {:.3f} kg",
                                                   t_s - since_, (level_ - *first_) / 1000.0)};
        waiting_ = false;
        level_ = m_g;
        since_ = t_s;
    }
    if (t_s - since_ < 3.0) return v;
    const double out_g = m_g - *first_;
    if (!fill_g_ || out_g >= 0.9 * *fill_g_) {
        v.end = true;
        v.reason = "the flow has ended";
        return v;
    }
    if (!waiting_) {
        waiting_ = true;
        v.event = {"flow_stopped",
                   fmt::format("{:.3f} of {:.3f} kg out: waiting up to {:g} s for the flow to "
                               "resume",
                               out_g / 1000.0, *fill_g_ / 1000.0, wait_s_)};
    } else if (t_s - since_ >= wait_s_) {
        v.end = true;
        v.reason = fmt::format(
            "the flow stopped with {:.3f} of {:.3f} kg out and did not resume within {:g} s "
            "(a clog)",
            out_g / 1000.0, *fill_g_ / 1000.0, wait_s_);
    }
    return v;
}

}  // namespace siloflux::analysis
