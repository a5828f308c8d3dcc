// The walls' contacts, as stateless functions: the base plane over its solid part (everywhere
// while the aperture is plugged), the hole's rim edge (the circle of radius D/2 in the plane
// z = 0) and the cylinder. A wall is at rest and of the grain's material: R* = r_i, m* = m_i, and
// the contact is the pair model of contact.hpp with the wall as j. docs/dem.md, "Walls".
#pragma once

#include <bit>
#include <cmath>
#include <cstdint>

#include "sim/dem/contact.hpp"

namespace siloflux::sim::dem {

// What a wall contact needs of the grain.
struct WallGrain {
    Vec3 x, v, w;
    double r, m;
};

// The silo's walls: the cylinder's and the hole's radius, and whether the hole is open.
struct WallGeometry {
    double R_cyl = 0, R_hole = 0;
    bool open = false;
};

// One wall contact of grain g: n the unit normal from the wall to the grain, dn > 0 the overlap,
// `hist` the contact's shear displacement (updated). Adds the force and the torques on the grain
// to F and T.
[[gnu::always_inline]] inline void wall_contact(const WallGrain& g, Vec3 n, double dn, Vec3& hist,
                                                const PairProps& props, double dt, double mu_s,
                                                double mu_r, Vec3& F, Vec3& T) {
    const Vec3 vrel = g.v - cross(g.r * g.w, n);
    const double vn = dot(vrel, n);
    const Vec3 vt = vrel - vn * n;
    const NormalContact nc = hertz_normal(dn, vn, g.r, g.m, props);
    const Vec3 Ft = tangential_history(hist, vt, n, dt, nc, mu_s);
    F = F + nc.Fn * n + Ft;
    T = T - g.r * cross(n, Ft);
    T = T + cdt_rolling_torque(g.w, n, mu_r, nc.Fn_elastic, g.r);
}

// A history cleared, written only if it holds a bit (most grains touch no wall: an unconditional
// store made every grain's history lines dirty, to be written back to memory, at every step).
[[gnu::always_inline]] inline void clear_history(Vec3& h) {
    if ((std::bit_cast<std::uint64_t>(h.x) | std::bit_cast<std::uint64_t>(h.y) |
         std::bit_cast<std::uint64_t>(h.z)) != 0)
        h = {};
}

// Every wall's contact with grain g, added to F and T. hist[0] is the base plane's history,
// hist[1] the rim's, hist[2] the cylinder's; a wall not touched has its history cleared.
[[gnu::always_inline]] inline void wall_contacts(const WallGrain& g, const WallGeometry& walls,
                                                 Vec3* hist, const PairProps& props, double dt,
                                                 double mu_s, double mu_r, Vec3& F, Vec3& T) {
    auto wall = [&](Vec3 n, double dn, Vec3& h) {
        wall_contact(g, n, dn, h, props, dt, mu_s, mu_r, F, T);
    };
    const Vec3 xi = g.x;
    const double ri = g.r;
    const double rho2 = xi.x * xi.x + xi.y * xi.y, rho = std::sqrt(rho2);
    bool plane = false, rim = false;
    if (!walls.open || rho >= walls.R_hole) {
        if (xi.z >= 0 && xi.z < ri) {
            wall({0, 0, 1}, ri - xi.z, hist[0]);
            plane = true;
        } else if (xi.z < 0 && xi.z > -ri) {
            wall({0, 0, -1}, ri + xi.z, hist[0]);
            plane = true;
        }
    } else if (rho > 0) {
        // Over the hole: the nearest point of the rim edge.
        const Vec3 p{walls.R_hole * xi.x / rho, walls.R_hole * xi.y / rho, 0};
        const Vec3 d = xi - p;
        const double dist = norm(d);
        if (dist < ri && dist > 0) {
            wall((1.0 / dist) * d, ri - dist, hist[1]);
            rim = true;
        }
    }
    if (!plane) clear_history(hist[0]);
    if (!rim) clear_history(hist[1]);
    const double dc = rho + ri - walls.R_cyl;
    if (dc > 0 && rho > 0) {
        wall({-xi.x / rho, -xi.y / rho, 0}, dc, hist[2]);
    } else {
        clear_history(hist[2]);
    }
}

}  // namespace siloflux::sim::dem
