#include "report/numbers.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

namespace siloflux::report {

namespace {
int decimals_for_two_digits(double x) {
    if (!(std::abs(x) > 0) || !std::isfinite(x)) return 6;
    return std::clamp(1 - static_cast<int>(std::floor(std::log10(std::abs(x)))), 0, 15);
}
}  // namespace

std::string two_digits(double x) { return fmt::format("{:.{}f}", x, decimals_for_two_digits(x)); }

std::string value_with_error(double value, double se) {
    if (!std::isfinite(se)) return fmt::format("{:.6g} ± (unknown)", value);
    if (!(se > 0)) return fmt::format("{:.6g} ± 0", value);
    const int d = decimals_for_two_digits(se);
    return fmt::format("{:.{}f} ± {:.{}f}", value, d, se, d);
}

}  // namespace siloflux::report
