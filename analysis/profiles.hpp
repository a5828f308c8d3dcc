// Profiles at the aperture (End Matter; Supplement S.IV and S.V), for DEM results.
// r is the distance from the aperture's centre, D its diameter, R = D/2; SI units.
#pragma once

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

}  // namespace siloflux::analysis
