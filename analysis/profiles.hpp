// Profiles at the aperture (End Matter; Supplement S.IV and S.V), for DEM results.
// r is the distance from the aperture's centre, D its diameter, R = D/2; SI units.
#pragma once

#include <string>
#include <vector>

namespace siloflux::analysis {

// Free-fall velocity profile u_z(r) = (5/4) sqrt(g D) [1 - (2r/D)^2]^(1/4); its aperture mean is
// sqrt(g D) (<f>_A = 4/5, so B = 5/4). Zero outside the aperture.
double free_fall_velocity(double r_m, double D_m, double g = 9.81);

// With the velocity correction of S.IV: B = (5/4) [1 - (D/d)^beta].
double corrected_velocity(double r_m, double D_m, double d_m, double beta, double g = 9.81);

// Packing profile phi(r) = phi_ff [1 - exp((r - R)/l)], zero outside the aperture.
double packing_profile(double r_m, double D_m, double phi_ff, double l_m);

// Its closed-form aperture average, (2/R^2) int_0^R phi(r) r dr =
// phi_ff [1 - 4 l/D + 8 l^2/D^2 (1 - exp(-D/(2 l)))].
double packing_profile_average(double D_m, double phi_ff, double l_m);

// Kinetic mean free path of hard spheres l_k = 1 / (sqrt(2) pi d^2 N), N = phi / (pi d^3 / 6)
// the number density (S.V; about 0.2 d for phi = 0.56).
double kinetic_mean_free_path(double d_m, double phi);

// The fits of the End Matter and S.V to the DEM's aperture fields. Each is ok only when its
// least-squares fit converged with determined parameters; otherwise `message` says why.
struct ApertureFit {
    bool ok = false;
    std::string message;
    std::vector<double> params, se;  // in the order the function names them
    double rmse = 0;
    int n = 0;  // points fitted
};

// One aperture's binned radial packing profile: bins of width d/2 centred on r_m = m d/2 (the
// last one cut at R), as sim/dem's ApertureFields writes them.
struct PackingProfile {
    double D_m = 0, d_m = 0;
    std::vector<double> r_m, phi;
};

// A bin's centroid in r (area-weighted over its annulus, cut at 0 and at R): the r at which
// the bin's mean is compared with a profile.
double bin_centroid(double r_centre_m, double d_m, double D_m);

// Fig. 3b / S5(e): phi(x) = phi_ff [1 - exp(-x / l)] in wall-normal coordinates x = R - r,
// fitted to every profile's bins at once. params = {phi_ff, l/d}.
ApertureFit fit_wall_normal_packing(const std::vector<PackingProfile>& profiles);

// Fig. S4: <phi>_A = phi_ff [1 - 4 l/D + 8 l^2/D^2 (1 - exp(-D/2l))] against D/d.
// params = {phi_ff, l/d}, both fitted.
ApertureFit fit_packing_average(const std::vector<double>& D_over_d,
                                const std::vector<double>& phi_A);

// Fig. 3a (S.IV): <u_z>_A / sqrt(gD) = 1 - (D/d)^beta. params = {beta}.
ApertureFit fit_velocity_ratio(const std::vector<double>& D_over_d,
                               const std::vector<double>& uz_over_sqrt_gD);

}  // namespace siloflux::analysis
