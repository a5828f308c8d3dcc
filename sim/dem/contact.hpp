// The contact model of the paper's LIGGGHTS runs (pair_style gran model hertz tangential
// history rolling_friction cdt), as stateless functions. Each equation here is the one in
// docs/dem.md; SI units.
//
// Conventions: n is the unit normal from j to i (from the wall to the grain); the forces and
// torques returned act on i; j receives the opposite force.
#pragma once

#include <cmath>

namespace siloflux::sim::dem {

struct Vec3 {
    double x = 0, y = 0, z = 0;
};
inline Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline Vec3 operator-(Vec3 a) { return {-a.x, -a.y, -a.z}; }
inline Vec3 operator*(double s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
inline double dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline Vec3 cross(Vec3 a, Vec3 b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
inline double norm(Vec3 a) { return std::sqrt(dot(a, a)); }

struct Material {
    double E = 1e6;      // Young's modulus, Pa
    double nu = 0.2;     // Poisson ratio
    double e = 0.5;      // coefficient of restitution
    double mu_s = 0.5;   // sliding friction
    double mu_r = 0.01;  // rolling friction (CDT)
    double rho = 2500;   // kg/m3
};

// Effective properties of a pair of one material (a wall uses the grain's own material):
//   Y* = 1 / [2 (1 - nu^2) / E],  G* = 1 / [2 * 2 (2 - nu)(1 + nu) / E],
//   beta = ln e / sqrt(ln^2 e + pi^2)   (< 0)
struct PairProps {
    double Ystar = 0, Gstar = 0, beta = 0;
    double root_2Y = 0, root_8G = 0;  // sqrt(2 Y*), sqrt(8 G*): for the damping below
};
inline PairProps pair_props(const Material& m) {
    PairProps p;
    p.Ystar = 1.0 / (2.0 * (1.0 - m.nu * m.nu) / m.E);
    p.Gstar = 1.0 / (2.0 * 2.0 * (2.0 - m.nu) * (1.0 + m.nu) / m.E);
    double le = std::log(m.e);
    p.beta = le / std::sqrt(le * le + M_PI * M_PI);
    p.root_2Y = std::sqrt(2.0 * p.Ystar);
    p.root_8G = std::sqrt(8.0 * p.Gstar);
    return p;
}

// Hertz normal force with viscous damping, and the stiffness/damping of the tangential spring:
//   S_n = 2 Y* sqrt(R* dn),  S_t = 8 G* sqrt(R* dn)
//   k_n = (4/3) Y* sqrt(R* dn),  k_t = S_t
//   g_n = -2 sqrt(5/6) beta sqrt(S_n m*),  g_t = -2 sqrt(5/6) beta sqrt(S_t m*)
//   F_n = k_n dn - g_n v_n   (v_n = v_rel . n, negative on approach; not clipped at zero)
// Computed with one square root for both dampings: sqrt(S m*) = sqrt(2 Y*) sqrt(sqrt(R* dn) m*)
// for S_n, and sqrt(8 G*) times the same for S_t.
struct NormalContact {
    double Fn = 0;          // along n, on i
    double Fn_elastic = 0;  // k_n dn: what CDT rolling friction uses
    double kt = 0, gt = 0;  // tangential spring and damping
};
inline NormalContact hertz_normal(double dn, double vn, double Rstar, double mstar,
                                  const PairProps& p) {
    constexpr double c = 1.8257418583505538;  // 2 sqrt(5/6)
    NormalContact out;
    double sq = std::sqrt(Rstar * dn);
    double St = 8.0 * p.Gstar * sq;
    double kn = (4.0 / 3.0) * p.Ystar * sq;
    double root = std::sqrt(sq * mstar);
    double gn = -c * p.beta * p.root_2Y * root;
    out.kt = St;
    out.gt = -c * p.beta * p.root_8G * root;
    out.Fn_elastic = kn * dn;
    out.Fn = out.Fn_elastic - gn * vn;
    return out;
}

// Tangential force with history. `xi` is the contact's shear displacement (kept per contact,
// updated here); vt the relative tangential velocity at the contact point; Fn the normal force.
//   xi += vt dt; xi -= (xi . n) n;  F_t = -k_t xi
//   |F_t| > mu_s |F_n|: F_t scaled to mu_s |F_n|, xi = -F_t / k_t (sliding, no damping)
//   else:                F_t -= g_t vt (sticking)
inline Vec3 tangential_history(Vec3& xi, Vec3 vt, Vec3 n, double dt, const NormalContact& nc,
                               double mu_s) {
    // Written without branches (both cases computed, one chosen), so that a loop over many
    // contacts can be vectorized; each case computes what it would alone.
    xi = xi + dt * vt;
    xi = xi - dot(xi, n) * n;
    const Vec3 Ft = -nc.kt * xi;
    const double Ft2 = dot(Ft, Ft);
    const double lim = mu_s * std::abs(nc.Fn);
    const bool slide = Ft2 > lim * lim;  // (then Ft2 > 0)
    const Vec3 Fs = (lim / std::sqrt(slide ? Ft2 : 1.0)) * Ft;
    const double back_any = -1.0 / (nc.kt > 0 ? nc.kt : 1.0);  // (divisions outside the selects)
    const double back = nc.kt > 0 ? back_any : 0.0;
    const Vec3 xs = back * Fs;
    const Vec3 Fk = Ft - nc.gt * vt;
    xi = {slide ? xs.x : xi.x, slide ? xs.y : xi.y, slide ? xs.z : xi.z};
    return {slide ? Fs.x : Fk.x, slide ? Fs.y : Fk.y, slide ? Fs.z : Fk.z};
}

// CDT rolling friction: with w_r = w_i - w_j (w_i for a wall),
//   M = mu_r (k_n dn) R* w_r / |w_r|, without its component along n; i receives -M.
inline Vec3 cdt_rolling_torque(Vec3 wr, Vec3 n, double mu_r, double Fn_elastic, double Rstar) {
    const double w = norm(wr);  // (no branch: see tangential_history)
    const double s_any = mu_r * Fn_elastic * Rstar / (w > 0 ? w : 1.0);
    const double s = w > 0 ? s_any : 0.0;
    Vec3 M = s * wr;
    M = M - dot(M, n) * n;
    return -M;
}

// Rayleigh time t_R = pi r sqrt(rho / G) / (0.1631 nu + 0.8766), G = E / (2 (1 + nu)).
inline double rayleigh_time(double r, const Material& m) {
    double G = m.E / (2.0 * (1.0 + m.nu));
    return M_PI * r * std::sqrt(m.rho / G) / (0.1631 * m.nu + 0.8766);
}

// Hertz collision time at relative impact speed v: t_H = 2.87 [m*^2 / (R* Y*^2 v)]^(1/5).
inline double hertz_time(double mstar, double Rstar, double Ystar, double v) {
    return 2.87 * std::pow(mstar * mstar / (Rstar * Ystar * Ystar * v), 0.2);
}

}  // namespace siloflux::sim::dem
