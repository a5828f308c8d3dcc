// Coarse-graining at the aperture (Supplement S.III, with the slips of its text corrected):
// a "puck" of height h = d/10 centred on the base plane, Cartesian cells of side dx = d/10
// whose centres lie within the aperture's radius R = D/2, each cell's solid fraction from the
// spheres that cut it (Kempe et al.'s level-set approximation) and its Eulerian velocity, from
// snapshots taken during the steady discharge.
#pragma once

#include <cmath>
#include <cstddef>
#include <iosfwd>
#include <vector>

#include "sim/dem/contact.hpp"

namespace siloflux::sim::dem {

struct ApertureFields {
    ApertureFields(double D_m, double d_m);

    // One snapshot at time t: grain centres, velocities and radii. Only the grains that reach
    // the thin layer at the aperture's plane count (`reaches`); the others may be left out of it.
    void add_snapshot(double t_s, const std::vector<Vec3>& x, const std::vector<Vec3>& v,
                      const std::vector<double>& r);
    bool reaches(Vec3 x, double r) const { return !(std::abs(x.z) > r + h_); }

    struct Result {
        int snapshots = 0;
        double phi_A = 0;             // <phi>_A, the mean solid fraction over the aperture
        double uphi_A = 0;            // <u_z phi>_A (u_z > 0 downwards), m/s
        double u_phase_A = 0;         // the paper's <u_z>_A: time mean of sum(phi u) / sum(phi)
        double u_area_A = 0;          // the plain area average of the binned velocity profile
        double u_centre = 0;          // u_c: the central bin of the profile
        double covariance_error = 0;  // |<u phi>_A - <u>_A <phi>_A| / <u phi>_A
        double area_m2 = 0;           // A = pi D^2 / 4
        double flux_kg_s(double rho) const;   // rho_g A <u_z phi>_A
        std::vector<double> r_m, phi_r, u_r;  // radial profiles, bins of d/2 out to R
    };
    // Time averages over the snapshots with t0 <= t <= t1 (the steady interval).
    Result result(double t0_s, double t1_s) const;

    // The snapshots taken so far, as bytes (a checkpoint's; state.cpp), and back into fields of
    // the same D and d. load throws std::runtime_error on a short or malformed stream.
    void save(std::ostream& out) const;
    void load(std::istream& in);

  private:
    double D_, d_, dx_, h_;
    int n_;                        // cells per side
    std::vector<int> cell_bin_;    // radial bin of each cell, -1 outside the aperture
    std::vector<double> cx_, cy_;  // cell centres
    int ncells_in_ = 0, nbins_ = 0;
    std::vector<int> bin_cells_;
    // Per snapshot: the aperture means and the per-bin sums.
    struct Snap {
        double t, phi, uphi, u_phase;
        bool has_phase;
        std::vector<double> bin_phi, bin_u;  // bin mean phi; bin phase velocity (NaN: empty)
    };
    std::vector<Snap> snaps_;
};

}  // namespace siloflux::sim::dem
