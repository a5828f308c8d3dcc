// The mini-DEM silo's configuration: its checks and the times its step is chosen from.
#include "sim/dem/silo_config.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "core/range.hpp"

namespace siloflux::sim::dem {

const char* to_string(SiloConfig::FillMode f) {
    return f == SiloConfig::FillMode::pack ? "pack" : "rain";
}

std::optional<SiloConfig::FillMode> parse_fill_mode(std::string_view s) {
    for (auto f : {SiloConfig::FillMode::rain, SiloConfig::FillMode::pack})
        if (s == to_string(f)) return f;
    return std::nullopt;
}

double SiloConfig::max_radius() const { return 0.5 * (d_m + 3.0 * d_std_m); }

SiloConfig::PackRegion SiloConfig::pack_region() const {
    const double d = d_m, s = d_std_m / d;
    const double v_grain = M_PI / 6 * d * d * d * (1 + 3 * s * s);  // the mean volume of a grain
    const double r = 0.5 * silo_d_m - 1.05 * max_radius();
    return {r, 2 * d, 2 * d + grains * v_grain / (0.2 * M_PI * r * r)};
}

double SiloConfig::rayleigh_time_s() const {
    double r_min = std::max(0.5 * (d_m - 3.0 * d_std_m), 0.15 * d_m);
    return rayleigh_time(r_min, material);
}

double SiloConfig::hertz_time_s() const {
    // The fastest impacts: grains rained in from about four column heights, or the jet.
    double r = 0.5 * d_m, m = material.rho * 4.0 / 3.0 * M_PI * r * r * r;
    double H =
        4.0 * grains * m / (material.rho * 0.6 * M_PI * 0.25 * silo_d_m * silo_d_m) + 10 * d_m;
    double v = std::sqrt(2.0 * g * H) + 1.0;
    PairProps p = pair_props(material);
    return hertz_time(m / 2.0, r / 2.0, p.Ystar, v);
}

double SiloConfig::safe_dt() const {
    return dt_fraction * std::min(rayleigh_time_s(), hertz_time_s());
}

void SiloConfig::validate() const {
    // Lengths are said in mm, as they are given (the fields are SI, m).
    auto positive = [](const char* name, double v, double scale, const char* unit) {
        if (!(v > 0) || !std::isfinite(v))
            throw std::invalid_argument(
                fmt::format("{} must be > 0 {}, not {:g} {}", name, unit, v * scale, unit));
    };
    positive("d", d_m, 1e3, "mm");
    positive("D (the aperture)", D_m, 1e3, "mm");
    positive("the silo's diameter", silo_d_m, 1e3, "mm");
    positive("E", material.E, 1.0, "Pa");
    positive("the density", material.rho, 1.0, "kg/m3");
    if (!(g >= 0) || !std::isfinite(g))
        throw std::invalid_argument(fmt::format("g must be >= 0, not {}", g));
    Range::below(0, 0.3 * d_m * 1e3, "mm (0.3 d)")
        .require<std::invalid_argument>("the d std", d_std_m * 1e3);
    if (!(material.nu > -1 && material.nu < 0.5))
        throw std::invalid_argument(
            fmt::format("Poisson ratio must lie in (-1, 0.5), not {}", material.nu));
    if (!(material.e > 0 && material.e <= 1))
        throw std::invalid_argument(
            fmt::format("restitution must lie in (0, 1], not {}", material.e));
    if (!(material.mu_s >= 0)) throw std::invalid_argument("sliding friction must be >= 0");
    if (!(material.mu_r >= 0)) throw std::invalid_argument("rolling friction must be >= 0");
    if (!(D_m < silo_d_m))
        throw std::invalid_argument(
            fmt::format("the aperture ({} mm) must be smaller than the silo ({} mm)", D_m * 1e3,
                        silo_d_m * 1e3));
    if (!(silo_d_m > 4 * max_radius()))
        throw std::invalid_argument("the silo must be wider than two grain diameters");
    // The cell grid spans the silo's width in cells of about d: bounded so that its size stays
    // an int and its memory sane. 1000 d is five times the paper's widest (20 cm of 1 mm grains).
    if (!(silo_d_m <= 1000 * d_m))
        throw std::invalid_argument(
            fmt::format("the silo ({} mm) must be at most 1000 grain diameters wide ({} mm)",
                        silo_d_m * 1e3, 1000 * d_m * 1e3));
    if (grains < 0 || grains > max_grains)
        throw std::invalid_argument(
            fmt::format("grains must be 0 to {}, not {}", max_grains, grains));
    if (threads < 1 || threads > 256)
        throw std::invalid_argument(fmt::format("threads must be 1 to 256, not {}", threads));
    Range::above(0, 60, "s")
        .require<std::invalid_argument>("the packed fill's fall time", pack_fall_s);
    Range::above(0, 2, "d").require<std::invalid_argument>("the skin", skin_d);
    Range::above(0, max_dt_fraction).require<std::invalid_argument>("the dt fraction", dt_fraction);
    if (!(dt >= 0) || !std::isfinite(dt))
        throw std::invalid_argument(fmt::format("dt must be >= 0 (0: automatic), not {}", dt));
    // A step far below the safe one gains nothing and makes a second of silo take days; the
    // step counts derived from it must also stay in range.
    const double t_rayleigh = rayleigh_time_s(), t_hertz = hertz_time_s(), safe = safe_dt();
    if (dt > 0 && dt < 1e-3 * safe)
        throw std::invalid_argument(fmt::format(
            "time step {:.3g} s is below a thousandth of the safe step ({:.3g} s)", dt, safe));
    const double limit = max_dt_fraction * std::min(t_rayleigh, t_hertz);
    if (dt > limit)
        throw std::invalid_argument(
            fmt::format("time step {:.3g} s is unsafe: it exceeds {} of the Rayleigh time ({:.3g} "
                        "s) or of the Hertz "
                        "time ({:.3g} s); use {:.3g} s or less (safe default: {:.3g} s)",
                        dt, max_dt_fraction, t_rayleigh, t_hertz, limit, safe));
}

}  // namespace siloflux::sim::dem
