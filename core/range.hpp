// The range a value given by the user must lie in, checked and stated by one object, so that a
// refusal states the range the check uses: "--discharge-s must be more than 0 and at most 3600 s,
// not 0", never "0 to 3600" for a range that leaves 0 out.
#pragma once

#include <fmt/format.h>

#include <string>
#include <string_view>

namespace siloflux {

class Range {
  public:
    // [lo, hi]: "0 to 1"
    static constexpr Range closed(double lo, double hi, std::string_view unit = {}) {
        return {lo, hi, true, true, unit};
    }
    // (lo, hi]: "more than 0 and at most 60 s"
    static constexpr Range above(double lo, double hi, std::string_view unit = {}) {
        return {lo, hi, false, true, unit};
    }
    // [lo, hi): "at least 0 and less than 100 g"
    static constexpr Range below(double lo, double hi, std::string_view unit = {}) {
        return {lo, hi, true, false, unit};
    }
    // (lo, hi): "more than 0 and less than 5 s"
    static constexpr Range open(double lo, double hi, std::string_view unit = {}) {
        return {lo, hi, false, false, unit};
    }

    // False for NaN.
    [[nodiscard]] constexpr bool contains(double x) const {
        return (lo_in_ ? x >= lo_ : x > lo_) && (hi_in_ ? x <= hi_ : x < hi_);
    }

    // The range in words, with its unit: "more than 0 and at most 3600 s".
    [[nodiscard]] std::string text() const {
        const std::string u = unit_.empty() ? std::string() : fmt::format(" {}", unit_);
        if (lo_in_ && hi_in_) return fmt::format("{:g} to {:g}{}", lo_, hi_, u);
        return fmt::format("{} {:g} and {} {:g}{}", lo_in_ ? "at least" : "more than", lo_,
                           hi_in_ ? "at most" : "less than", hi_, u);
    }

    // The refusal of x: "WHAT must be RANGE, not X".
    [[nodiscard]] std::string refusal(std::string_view what, double x) const {
        return fmt::format("{} must be {}, not {:g}", what, text(), x);
    }

    // Throws Error(refusal(what, x)) when x is outside.
    template <class Error>
    void require(std::string_view what, double x) const {
        if (!contains(x)) throw Error(refusal(what, x));
    }

  private:
    constexpr Range(double lo, double hi, bool lo_in, bool hi_in, std::string_view unit)
        : lo_(lo), hi_(hi), lo_in_(lo_in), hi_in_(hi_in), unit_(unit) {}
    double lo_, hi_;
    bool lo_in_, hi_in_;
    std::string_view unit_;
};

}  // namespace siloflux
