#include "sim/analytic_discharge.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <stdexcept>

#include "core/range.hpp"

namespace siloflux::sim {

void AnalyticDischarge::validate() const {
    Range::below(0, 1e5, "g/s").require<std::invalid_argument>("flux", flux_g_s);
    if (!(open_at_s >= 0.0))
        throw std::invalid_argument(fmt::format("opening time must be >= 0 s, not {}", open_at_s));
    Range::below(0, 60, "s").require<std::invalid_argument>("onset", onset_s);
    if (!(fill_g > 0.0))
        throw std::invalid_argument(fmt::format("fill must be > 0 g, not {}", fill_g));
    if (!(container_g >= 0.0))
        throw std::invalid_argument(
            fmt::format("container mass must be >= 0 g, not {}", container_g));
}

double AnalyticDischarge::mass_g(double t_s) const {
    double tau = t_s - open_at_s;
    if (tau <= 0.0) return container_g;
    double m =
        tau < onset_s ? flux_g_s * tau * tau / (2.0 * onset_s) : flux_g_s * (tau - onset_s / 2.0);
    return container_g + std::min(m, fill_g);
}

double AnalyticDischarge::end_s() const {
    if (flux_g_s <= 0.0) return 1e300;
    return open_at_s + fill_g / flux_g_s + onset_s / 2.0;
}

}  // namespace siloflux::sim
