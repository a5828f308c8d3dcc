// The configuration of a mini-DEM silo (its grains, walls, step, fill, threads), apart from the
// silo itself: what a run's arguments, a LIGGGHTS deck and the benchmarks describe a run by.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string_view>

#include "sim/dem/contact.hpp"

namespace siloflux::sim::dem {

struct SiloConfig {
    Material material;
    double d_m = 2e-3;        // mean grain diameter
    double d_std_m = 0.0;     // its standard deviation (normal, truncated at 3 sigma)
    double D_m = 10e-3;       // aperture diameter
    double silo_d_m = 40e-3;  // cylinder's inner diameter
    int grains = 2000;
    static constexpr int max_grains = 20000000;  // far beyond one machine; keeps counts in an int
    double g = 9.81;
    double dt = 0.0;  // 0: dt_fraction of the smaller of the Rayleigh and Hertz times
    double dt_fraction = 0.1;
    double max_dt_fraction = 0.2;  // a larger step is refused
    double skin_d = 0.3;           // neighbour-list skin, in mean diameters
    bool recycle = true;           // grains that leave are put back on top of the column
    std::uint64_t seed = 1;
    int threads = 1;
    // Below this many grains per thread the loops run on one thread whatever `threads` says: a
    // parallel loop then costs more than it saves (docs/dem.md, "Speed"), and on a machine shared
    // with other processes each fork and join can wait a whole time slice. The result is the same
    // either way.
    std::size_t min_grains_per_thread = 500;
    // The cell order of the spatial sort: by default the one whose cut between the threads'
    // ranges is smaller (z where the grains stand taller than about 0.8 silo diameters, else x);
    // z or x forces one (bench_dem_threads compares them).
    enum class SortOrder { automatic, z, x };
    SortOrder sort_order = SortOrder::automatic;
    // How the grains go in: rained in layer by layer from just above the column (as the lab's
    // funnel does), or all at once at random in a tall cylinder about 20 % solid, left to fall
    // for `pack_fall_s` before the settling test (as the LIGGGHTS deck's insert/pack does, so the
    // two engines can also start from the same kind of fill).
    enum class FillMode { rain, pack };  // named by to_string below
    FillMode fill_mode = FillMode::rain;
    double pack_fall_s = 1.5;       // the deck's default --fill-s
    double settle_ke_ratio = 1e-4;  // settled when KE < ratio * N m g d
    double max_settle_s = 3.0;

    // Throws std::invalid_argument naming the field (an unsafe dt: with the safe one).
    void validate() const;
    // The Rayleigh time of the smallest grain and the Hertz time at the largest expected
    // impact speed (free fall from the insertion height); the step is the smaller times
    // dt_fraction.
    double rayleigh_time_s() const;
    double hertz_time_s() const;
    double safe_dt() const;
    double max_radius() const;
    // The exit plane: a grain whose centre falls below it, two of the largest diameters below
    // the plate, has left the silo and its mass counts in M(t) (the LIGGGHTS deck counts there
    // too).
    double exit_z() const { return -4.0 * max_radius(); }
    // The packed fill's region, the LIGGGHTS deck's insert/pack region too: a cylinder of radius
    // r (R - 1.05 r_max) from z0 = 2 d above the base to z1, tall enough to be 20 % solid.
    struct PackRegion {
        double r, z0, z1;
    };
    PackRegion pack_region() const;
};

const char* to_string(SiloConfig::FillMode f);                            // rain, pack
std::optional<SiloConfig::FillMode> parse_fill_mode(std::string_view s);  // to_string's names

// The mass that has left the silo by a time, t = 0 at the opening: a discharge's M_out(t).
struct OutflowSample {
    double t_s, mass_out_kg;
};

}  // namespace siloflux::sim::dem
