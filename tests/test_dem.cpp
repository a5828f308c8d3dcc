// The mini-DEM against closed forms: the contact kernels, a rebound, the Hertz overlap at rest,
// Coulomb sliding and CDT rolling friction; the packing of a rained-in column; determinism.
#include <catch2/catch.hpp>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <numeric>
#include <random>
#include <vector>

#include <omp.h>

#include "sim/dem/aperture_fields.hpp"
#include "sim/dem/contact.hpp"
#include "sim/dem/silo.hpp"
#include "sim/dem/walls.hpp"

using namespace siloflux::sim::dem;

namespace {
SiloConfig plate_config(double g = 9.81) {
    SiloConfig c;
    c.silo_d_m = 0.2;  // far walls: only the base plate matters
    c.D_m = 0.01;
    c.g = g;
    c.grains = 0;
    return c;
}
// A small silo that fills in a few seconds: 300 grains in a 20 mm silo, an 8 mm aperture.
SiloConfig small_silo(std::uint64_t seed) {
    SiloConfig c;
    c.silo_d_m = 0.02;
    c.D_m = 0.008;
    c.grains = 300;
    c.seed = seed;
    c.max_settle_s = 0.1;
    return c;
}
constexpr double r = 1e-3;
// The Hertz overlap of a grain of radius r resting on the plate: m g = (4/3) Y* sqrt(r) dn^(3/2).
double rest_overlap(const SiloConfig& c) {
    auto p = pair_props(c.material);
    double m = c.material.rho * 4.0 / 3.0 * M_PI * r * r * r;
    return std::pow(3 * m * c.g / (4 * p.Ystar * std::sqrt(r)), 2.0 / 3.0);
}
}  // namespace

TEST_CASE("kernels: effective properties and Hertz stiffness as LIGGGHTS defines them") {
    Material m;  // E = 1 MPa, nu = 0.2, e = 0.5
    auto p = pair_props(m);
    CHECK(p.Ystar == Approx(1e6 / (2 * 0.96)));
    CHECK(p.Gstar == Approx(1e6 / (4 * 1.8 * 1.2)));
    CHECK(p.beta == Approx(std::log(0.5) / std::sqrt(std::log(0.5) * std::log(0.5) + M_PI * M_PI)));
    auto nc = hertz_normal(1e-5, 0.0, 5e-4, 5e-6, p);
    CHECK(nc.Fn == Approx(4.0 / 3.0 * p.Ystar * std::sqrt(5e-4 * 1e-5) * 1e-5));
    CHECK(nc.kt == Approx(8 * p.Gstar * std::sqrt(5e-4 * 1e-5)));
    // The dampings as dem-reference.md writes them, g = -2 sqrt(5/6) beta sqrt(S m*), against the
    // kernel's one-square-root form (1e-12: the two differ by rounding only).
    {
        const double sq = std::sqrt(5e-4 * 1e-5), Sn = 2 * p.Ystar * sq, St = 8 * p.Gstar * sq;
        const double c = 2 * std::sqrt(5.0 / 6.0);
        CHECK(nc.gt == Approx(-c * p.beta * std::sqrt(St * 5e-6)).epsilon(1e-12));
        const double vn = 0.1, gn = -c * p.beta * std::sqrt(Sn * 5e-6);
        CHECK(hertz_normal(1e-5, vn, 5e-4, 5e-6, p).Fn == Approx(nc.Fn - gn * vn).epsilon(1e-12));
    }
    // Damping opposes approach (v_n < 0 adds repulsion) and separation (subtracts).
    CHECK(hertz_normal(1e-5, -0.1, 5e-4, 5e-6, p).Fn > nc.Fn);
    CHECK(hertz_normal(1e-5, 0.1, 5e-4, 5e-6, p).Fn < nc.Fn);
    // Time scales of the dem reference: d = 2 mm, E = 1 MPa, nu = 0.2, rho = 2500.
    CHECK(rayleigh_time(1e-3, m) == Approx(2.7e-4).epsilon(0.02));
}

TEST_CASE("kernels: the tangential spring sticks below mu_s F_n and slides at it") {
    Material m;
    auto p = pair_props(m);
    auto nc = hertz_normal(1e-5, 0.0, 1e-3, 1e-5, p);
    Vec3 xi{}, n{0, 0, 1};
    Vec3 F = tangential_history(xi, {1e-3, 0, 0}, n, 1e-5, nc, 0.5);
    CHECK(xi.x == Approx(1e-8));
    CHECK(F.x == Approx(-nc.kt * 1e-8 - nc.gt * 1e-3));
    Vec3 big{};
    Vec3 Fs = tangential_history(big, {100.0, 0, 0}, n, 1e-3, nc, 0.5);
    CHECK(std::abs(Fs.x) == Approx(0.5 * nc.Fn));
    CHECK(big.x == Approx(-Fs.x / nc.kt));
    // The history is projected onto the tangent plane.
    Vec3 tilted{1e-8, 0, 1e-8};
    tangential_history(tilted, {}, n, 1e-5, nc, 0.5);
    CHECK(tilted.z == 0.0);
    // CDT: constant magnitude mu_r F R*, against the relative rotation, no component along n.
    Vec3 M = cdt_rolling_torque({0, 5.0, 3.0}, n, 0.01, 2.0, 1e-3);
    CHECK(M.y == Approx(-0.01 * 2.0 * 1e-3 * 5.0 / std::sqrt(34.0)));
    CHECK(M.z == 0.0);
}

namespace {

// One step of velocity Verlet replayed by hand with the stateless kernels of contact.hpp, for
// grains whose contacts the test names: the forces and torques at the start (histories from
// zero), the half kick and the drift, the forces again at the new positions with the half-kicked
// velocities (histories carried), the second half kick. g = 0.
struct Grain {
    Vec3 x, v, w;
    double r = 0, m = 0, I = 0;
    Vec3 F, T;
};
struct Contact {  // a pair (a, b; b = -1: a wall of normal n from the wall to the grain)
    int a = 0, b = -1;
    Vec3 xi;  // the shear history, in a's view
};
using WallOverlap = void (*)(const Grain& g, Vec3& n, double& dn);

void contact_forces(std::vector<Grain>& gs, std::vector<Contact>& cs, const Material& mat,
                    double dt, WallOverlap wall) {
    const PairProps p = pair_props(mat);
    for (auto& g : gs) g.F = {}, g.T = {};
    for (auto& c : cs) {
        Grain& a = gs[static_cast<std::size_t>(c.a)];
        if (c.b >= 0) {
            Grain& b = gs[static_cast<std::size_t>(c.b)];
            const Vec3 d = a.x - b.x;
            const double dist = norm(d), dn = a.r + b.r - dist;
            const Vec3 n = (1.0 / dist) * d;
            const Vec3 vrel = (a.v - b.v) - cross(a.r * a.w + b.r * b.w, n);
            const double vn = dot(vrel, n);
            const double Rs = a.r * b.r / (a.r + b.r), ms = a.m * b.m / (a.m + b.m);
            const NormalContact nc = hertz_normal(dn, vn, Rs, ms, p);
            const Vec3 Ft = tangential_history(c.xi, vrel - vn * n, n, dt, nc, mat.mu_s);
            const Vec3 f = nc.Fn * n + Ft, tc = cross(n, Ft);
            const Vec3 roll = cdt_rolling_torque(a.w - b.w, n, mat.mu_r, nc.Fn_elastic, Rs);
            a.F = a.F + f, b.F = b.F - f;
            a.T = a.T - a.r * tc + roll, b.T = b.T - b.r * tc - roll;
        } else {
            Vec3 n;
            double dn = 0;
            wall(a, n, dn);
            const Vec3 vrel = a.v - cross(a.r * a.w, n);
            const double vn = dot(vrel, n);
            const NormalContact nc = hertz_normal(dn, vn, a.r, a.m, p);
            const Vec3 Ft = tangential_history(c.xi, vrel - vn * n, n, dt, nc, mat.mu_s);
            a.F = a.F + nc.Fn * n + Ft;
            a.T =
                a.T - a.r * cross(n, Ft) + cdt_rolling_torque(a.w, n, mat.mu_r, nc.Fn_elastic, a.r);
        }
    }
}

void verlet_step(std::vector<Grain>& gs, std::vector<Contact>& cs, const Material& mat, double dt,
                 WallOverlap wall = nullptr) {
    contact_forces(gs, cs, mat, dt, wall);
    for (auto& g : gs) {
        g.v = g.v + (0.5 * dt / g.m) * g.F, g.w = g.w + (0.5 * dt / g.I) * g.T;
        g.x = g.x + dt * g.v;
    }
    contact_forces(gs, cs, mat, dt, wall);
    for (auto& g : gs) g.v = g.v + (0.5 * dt / g.m) * g.F, g.w = g.w + (0.5 * dt / g.I) * g.T;
}

Grain grain_at(const Silo& s, std::size_t i) {
    Grain g{s.position(i), s.velocity(i), s.omega(i), s.radius(i), s.mass(i), 0, {}, {}};
    g.I = 0.4 * g.m * g.r * g.r;
    return g;
}

// |a - b| against the scale of b: the silo sums the same terms, possibly in another order.
void check_close(Vec3 got, Vec3 want, double scale, const char* what) {
    INFO(what << ": got " << got.x << " " << got.y << " " << got.z << ", want " << want.x << " "
              << want.y << " " << want.z);
    CHECK(norm(got - want) <= 1e-10 * scale);
}

}  // namespace

TEST_CASE(
    "a grain-grain contact with sliding and spin: the tangential spring and rolling torque, one "
    "step by hand") {
    // Two grains overlapping by 10 um, far from every wall, g = 0; the lower one slides across
    // the upper at 5 cm/s and both spin: the step's forces and torques on both grains, their
    // velocities and spins, equal the kernels' applied by hand (the contact point's velocity
    // with both spins, n from j to i, the torques -r n x F_t on each and the CDT torque
    // opposite on the two).
    auto c = plate_config(0.0);
    Silo s(c);
    s.add_grain({0, 0, 0.05}, {0.05, 0, -0.01}, {0, 3.0, 20.0}, r);
    s.add_grain({0, 0, 0.05 + 2 * r - 1e-5}, {0, 0.01, 0}, {-5.0, 0, 0}, r);
    std::vector<Grain> gs{grain_at(s, 0), grain_at(s, 1)};
    std::vector<Contact> cs{{0, 1, {}}};
    s.step();
    verlet_step(gs, cs, c.material, s.dt());
    const double Fs = norm(gs[0].F);
    REQUIRE(Fs > 0);
    REQUIRE(norm(cs[0].xi) > 0);  // the spring is loaded
    for (std::size_t k = 0; k < 2; ++k) {
        INFO("grain " << k);
        check_close(s.force(k), gs[k].F, Fs, "force");
        check_close(s.velocity(k), gs[k].v, norm(gs[k].v), "velocity");
        check_close(s.omega(k), gs[k].w, norm(gs[k].w), "spin");
        check_close(s.position(k), gs[k].x, 0.05, "position");
    }
}

TEST_CASE("kernels: each wall alone, the plate, the rim edge and the cylinder") {
    // The wall kernels called alone, against the pair model with the wall as a grain at rest of
    // the same material (R* = r, m* = m). Tolerances 1e-12 relative: the same formulas, so only
    // rounding can differ.
    const Material mat;
    const PairProps p = pair_props(mat);
    const double r = 1e-3, m = mat.rho * 4.0 / 3.0 * M_PI * r * r * r, dt = 1e-5, dn = 2e-6;
    const siloflux::sim::dem::WallGeometry plugged{0.01, 0.004, false}, open{0.01, 0.004, true};
    auto run = [&](WallGrain g, const siloflux::sim::dem::WallGeometry& w, Vec3* hist) {
        Vec3 F{}, T{};
        wall_contacts(g, w, hist, p, dt, mat.mu_s, mat.mu_r, F, T);
        return std::pair{F, T};
    };
    const Vec3 stale{1e-9, 1e-9, 0};
    SECTION(
        "the plate, plugged over the hole: F_n along +z, nothing else; other histories cleared") {
        Vec3 hist[3] = {{}, stale, stale};
        auto [F, T] = run({{0.0, 0.0, r - dn}, {}, {}, r, m}, plugged, hist);
        CHECK(F.z == Approx(hertz_normal(dn, 0.0, r, m, p).Fn).epsilon(1e-12));
        CHECK(F.x == 0.0);
        CHECK(F.y == 0.0);
        CHECK(norm(T) == 0.0);
        CHECK(norm(hist[1]) == 0.0);
        CHECK(norm(hist[2]) == 0.0);
    }
    SECTION("the plate from below (a grain just under it, plugged): F_n along -z") {
        Vec3 hist[3] = {};
        auto [F, T] = run({{0.002, 0.0, -(r - dn)}, {}, {}, r, m}, plugged, hist);
        CHECK(F.z == Approx(-hertz_normal(dn, 0.0, r, m, p).Fn).epsilon(1e-12));
    }
    SECTION(
        "over the open hole the plate is not felt; the rim edge pushes from its nearest point") {
        // The grain's centre 0.4 r above the plane and inside the hole, so that its distance to
        // the rim point (R_hole, 0, 0) is r - dn.
        const double h = 0.4 * r, a = std::sqrt((r - dn) * (r - dn) - h * h);
        Vec3 hist[3] = {stale, {}, {}};
        auto [F, T] = run({{0.004 - a, 0.0, h}, {}, {}, r, m}, open, hist);
        const double Fn = hertz_normal(dn, 0.0, r, m, p).Fn;
        CHECK(F.x == Approx(-Fn * a / (r - dn)).epsilon(1e-12));
        CHECK(F.z == Approx(Fn * h / (r - dn)).epsilon(1e-12));
        CHECK(norm(hist[0]) == 0.0);
        // The same grain with the hole plugged sits on the plate instead (0.4 r < r).
        Vec3 hist2[3] = {};
        auto [F2, T2] = run({{0.004 - a, 0.0, h}, {}, {}, r, m}, plugged, hist2);
        CHECK(F2.x == 0.0);
        CHECK(F2.z == Approx(hertz_normal(r - h, 0.0, r, m, p).Fn).epsilon(1e-12));
    }
    SECTION(
        "the cylinder: n from the wall to the axis; sliding at mu_s F_n with torque -r n x F_t") {
        const double rho = 0.01 - r + dn;
        Vec3 hist[3] = {};
        // Sliding fast along +y, spinning about z: the tangential force saturates.
        auto [F, T] =
            run({{rho, 0.0, 0.02}, {0.0, 1.0, 0.0}, {0.0, 0.0, 5.0}, r, m}, plugged, hist);
        const Vec3 n{-1, 0, 0};
        const NormalContact nc = hertz_normal(dn, 0.0, r, m, p);
        CHECK(F.x == Approx(-nc.Fn).epsilon(1e-12));
        const Vec3 Ft{0.0, F.y, F.z};
        CHECK(norm(Ft) == Approx(mat.mu_s * nc.Fn).epsilon(1e-12));
        CHECK(F.y < 0);  // against the sliding, which is v - r w x n = (0, 1 + 5 r, 0)
        const Vec3 roll = cdt_rolling_torque({0.0, 0.0, 5.0}, n, mat.mu_r, nc.Fn_elastic, r);
        const Vec3 want = -r * cross(n, Ft) + roll;
        CHECK(T.x == Approx(want.x).margin(1e-15));
        CHECK(T.y == Approx(want.y).margin(1e-15));
        CHECK(T.z == Approx(want.z).epsilon(1e-12));
        CHECK(T.z < 0);  // the wall's friction slows the spin that adds to the sliding
    }
    SECTION("no wall within reach: no force, every history cleared") {
        Vec3 hist[3] = {stale, stale, stale};
        auto [F, T] = run({{0.0, 0.0, 0.02}, {0.0, 0.0, -1.0}, {}, r, m}, open, hist);
        CHECK(norm(F) == 0.0);
        CHECK(norm(T) == 0.0);
        for (const auto& h : hist) CHECK(norm(h) == 0.0);
    }
}

TEST_CASE("the cylinder wall and the rim edge: contacts with sliding and spin, one step by hand") {
    auto c = plate_config(0.0);
    c.silo_d_m = 0.02;  // R = 10 mm
    c.D_m = 0.008;      // the hole's radius: 4 mm
    SECTION("the cylinder: n points from the wall to the axis, the overlap r + rho - R") {
        Silo s(c);
        const double R = 0.01, rho = R - r + 2e-5;
        s.add_grain({rho * 0.6, rho * 0.8, 0.005}, {0.0, 0.0, 0.04}, {2.0, -1.0, 8.0}, r);
        std::vector<Grain> gs{grain_at(s, 0)};
        std::vector<Contact> cs{{0, -1, {}}};
        s.step();
        verlet_step(gs, cs, c.material, s.dt(), [](const Grain& g, Vec3& n, double& dn) {
            const double q = std::hypot(g.x.x, g.x.y);
            n = {-g.x.x / q, -g.x.y / q, 0};
            dn = q + g.r - 0.01;
        });
        REQUIRE(norm(cs[0].xi) > 0);
        check_close(s.force(0), gs[0].F, norm(gs[0].F), "force");
        check_close(s.velocity(0), gs[0].v, norm(gs[0].v), "velocity");
        check_close(s.omega(0), gs[0].w, norm(gs[0].w), "spin");
    }
    SECTION("the rim: over the open hole, n from the edge's nearest point to the centre") {
        Silo s(c);
        s.set_open(true);
        const double Rh = 0.004;
        // The centre 0.3 r inside the hole's radius and 0.5 r above the plate: 0.583 r from the
        // edge circle (overlap 0.417 r would be violent: this is 0.99 r away, 10 um in).
        const double a = 0.6 * r, h = std::sqrt((r - 1e-5) * (r - 1e-5) - a * a);
        s.add_grain({Rh - a, 0.0, h}, {0.01, 0.03, -0.02}, {0.0, 4.0, 1.0}, r);
        std::vector<Grain> gs{grain_at(s, 0)};
        std::vector<Contact> cs{{0, -1, {}}};
        s.step();
        verlet_step(gs, cs, c.material, s.dt(), [](const Grain& g, Vec3& n, double& dn) {
            const double q = std::hypot(g.x.x, g.x.y);
            const Vec3 edge{0.004 * g.x.x / q, 0.004 * g.x.y / q, 0};
            const Vec3 d = g.x - edge;
            n = (1.0 / norm(d)) * d;
            dn = g.r - norm(d);
        });
        REQUIRE(norm(cs[0].xi) > 0);
        check_close(s.force(0), gs[0].F, norm(gs[0].F), "force");
        check_close(s.velocity(0), gs[0].v, norm(gs[0].v), "velocity");
        check_close(s.omega(0), gs[0].w, norm(gs[0].w), "spin");
    }
}

namespace {
// A pyramid on the plate: B resting in the groove of A1 and A2, which friction with the plate
// keeps from sliding apart; B pushed sideways, so that every contact's spring loads and swings
// (B in the groove, A1 and A2 on the plate). And `spectators` grains far out near the cylinder,
// on the plate, sliding fast, so that the neighbour list is rebuilt every few steps (and, from
// 512 grains, the arrays sorted). The pyramid's grains are found by where they are.
struct Pyramid {
    Vec3 A1, A2, B;
    long builds = 0;
    double t_s = 0;
};
Pyramid pyramid_after(int spectators, long steps) {
    SiloConfig c = plate_config();
    c.silo_d_m = 0.2;
    Silo s(c);
    const double rest = rest_overlap(c), gap = 1e-6;
    s.add_grain({-(r - gap), 0, r - rest}, {}, {}, r);
    s.add_grain({r - gap, 0, r - rest}, {}, {}, r);
    s.add_grain({0, 0, r - rest + std::sqrt(3.0) * r - gap}, {0.01, 0, 0}, {}, r);
    for (int k = 0; k < spectators; ++k) {  // rings at 80-95 mm, moving along them at 1 m/s
        const double phi = 2 * M_PI * k / spectators, rad = 0.08 + 0.015 * (k % 5) / 4.0;
        s.add_grain({rad * std::cos(phi), rad * std::sin(phi), r - rest},
                    {-std::sin(phi), std::cos(phi), 0}, {}, r);
    }
    s.advance(steps);
    Pyramid out;
    out.builds = s.neighbour_builds();
    out.t_s = s.time();
    for (std::size_t i = 0; i < s.size(); ++i) {
        const Vec3 x = s.position(i);
        if (std::hypot(x.x, x.y) > 0.01) continue;
        (x.z > 2 * r ? out.B : x.x < 0 ? out.A1 : out.A2) = x;
    }
    return out;
}
}  // namespace

TEST_CASE("shear histories survive neighbour rebuilds and the spatial sort") {
    // The pyramid's springs evolve the same, to the last bits' noise, whether the rest of the
    // silo makes the list be rebuilt often and the grains re-indexed by the sort, or hardly at
    // all. A history dropped or given to the wrong pair at a rebuild or a sort changes the
    // tangential forces, and the grains' paths with them.
    const long steps = 3000;
    auto alone = pyramid_after(0, steps);
    auto rebuilt = pyramid_after(300, steps);  // fewer than 512 grains: rebuilds, no sort
    auto sorted = pyramid_after(700, steps);   // from 512 grains: sorted every 25 builds
    INFO("builds: " << alone.builds << ", " << rebuilt.builds << ", " << sorted.builds);
    CHECK(5 * alone.builds < rebuilt.builds);
    CHECK(rebuilt.builds >= 50);
    CHECK(sorted.builds >= 50);  // at least two sorts
    // The pyramid held (B still in the groove) and its springs did work: B moved sideways less
    // than the push alone would have taken it.
    INFO("B at " << alone.B.x << ", " << alone.B.z << " m after " << alone.t_s << " s");
    CHECK(alone.B.z > 2.5 * r);
    CHECK(std::abs(alone.B.x) > 1e-7);
    CHECK(std::abs(alone.B.x) < 0.5 * 0.01 * alone.t_s);
    for (const auto* run : {&rebuilt, &sorted}) {
        check_close(run->A1, alone.A1, r, "A1");
        check_close(run->A2, alone.A2, r, "A2");
        check_close(run->B, alone.B, r, "B");
    }
}

namespace {
// 600 grains of three sizes on a lattice in a plugged 30 mm silo, each with its own velocity and
// spin, added in the order `order` (order[p]: the grain added p-th), then stepped. Read back by
// grain (its number from insertion names it): position, velocity, spin, radius, mass.
struct Cloud {
    std::vector<Vec3> x, v, w;
    std::vector<double> r, m;
    long builds = 0;
    std::size_t touching = 0;
};
Cloud cloud_after(const std::vector<std::size_t>& order, long steps) {
    SiloConfig c = plate_config();
    c.silo_d_m = 0.03;
    c.d_std_m = 2e-4;  // (radii up to 1.3 mm: a cell is 3.2 mm)
    Silo s(c);
    const std::size_t n = order.size();
    std::vector<Vec3> x0, v0, w0;
    std::vector<double> r0;
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> u(-1, 1);
    // A lattice 3.3 mm apart, wider than a cell, so that no two grains share one: the sort has
    // no ties to break by index, and any order of insertion sorts into the same order.
    const double a = 3.3e-3;
    for (int k = 0; x0.size() < n; ++k) {
        const int ix = k % 9 - 4, iy = k / 9 % 9 - 4, iz = k / 81;
        if (std::hypot(ix * a, iy * a) > 0.0125) continue;
        x0.push_back({ix * a, iy * a, 1.5e-3 + iz * a});
        v0.push_back({0.5 * u(rng), 0.5 * u(rng), 0.5 * u(rng)});
        w0.push_back({300 * u(rng), 300 * u(rng), 300 * u(rng)});
        r0.push_back(std::array{0.85e-3, 1.0e-3, 1.15e-3}[static_cast<std::size_t>(k % 3)]);
    }
    for (std::size_t g : order) s.add_grain(x0[g], v0[g], w0[g], r0[g]);
    Cloud out;
    for (long k = 0; k < steps; ++k) {
        s.step();
        out.touching = std::max(out.touching, s.touching_pairs());
    }
    out.builds = s.neighbour_builds();
    std::vector<Vec3> x, v;
    std::vector<double> rr;
    std::vector<std::int64_t> id;
    s.snapshot(x, v, rr, id);
    REQUIRE(x.size() == n);  // (plugged: every grain still in, so entry e is grain index e)
    out.x.resize(n), out.v.resize(n), out.w.resize(n), out.r.resize(n), out.m.resize(n);
    for (std::size_t e = 0; e < n; ++e) {
        const std::size_t g = order[static_cast<std::size_t>(id[e] - 1)];
        out.x[g] = x[e], out.v[g] = v[e], out.w[g] = s.omega(e), out.r[g] = rr[e];
        out.m[g] = s.mass(e);
    }
    return out;
}
}  // namespace

TEST_CASE("the spatial sort carries every grain's data with it, whatever the order of insertion") {
    // The same 600 grains added in order and in a shuffled order: the first neighbour build sorts
    // both into one order (one grain a cell: no ties), and from there the two silos are the same
    // silo, so every grain ends the same to the last bit. A per-grain array that the sort leaves
    // behind gives its values to other grains in the shuffled silo (its positions, say: the
    // grains then jump) and the two part.
    constexpr std::size_t n = 600;
    std::vector<std::size_t> in_order(n);
    std::iota(in_order.begin(), in_order.end(), 0);
    std::vector<std::size_t> shuffled = in_order;
    std::shuffle(shuffled.begin(), shuffled.end(), std::mt19937_64(11));
    const long steps = 600;
    const Cloud a = cloud_after(in_order, steps), b = cloud_after(shuffled, steps);
    INFO("builds " << a.builds << ", most touching pairs " << a.touching);
    CHECK(a.builds >= 2);
    CHECK(a.touching >= 20);  // (the grains met each other and the walls: forces, histories)
    std::size_t differ = 0;
    for (std::size_t g = 0; g < n; ++g) {
        const bool same = a.x[g].x == b.x[g].x && a.x[g].y == b.x[g].y && a.x[g].z == b.x[g].z &&
                          a.v[g].x == b.v[g].x && a.v[g].y == b.v[g].y && a.v[g].z == b.v[g].z &&
                          a.w[g].x == b.w[g].x && a.w[g].y == b.w[g].y && a.w[g].z == b.w[g].z &&
                          a.r[g] == b.r[g] && a.m[g] == b.m[g];
        differ += same ? 0 : 1;
    }
    CHECK(differ == 0);
}

TEST_CASE("a grain dropped on the plate rebounds with the restitution e") {
    for (double e : {0.5, 0.8}) {
        auto c = plate_config(0.0);  // no gravity: the impact and rebound speeds are clean
        c.material.e = e;
        Silo s(c);
        s.add_grain({0, 0, 1.5 * r}, {0, 0, -1.0}, {}, r);
        s.run(0.01);
        // With the normal force not clipped at zero (LIGGGHTS' default) the Hertz damping of
        // this model gives the nominal e; 1 % allows the step's discretisation.
        INFO("e = " << e);
        CHECK(s.velocity(0).z == Approx(e * 1.0).epsilon(0.01));
    }
}

TEST_CASE("two grains colliding head-on also separate with e, momentum conserved") {
    auto c = plate_config(0.0);
    Silo s(c);
    s.add_grain({-1.5 * r, 0, 0.05}, {0.5, 0, 0}, {}, r);
    s.add_grain({1.5 * r, 0, 0.05}, {-0.5, 0, 0}, {}, r);
    s.run(0.01);
    // 2 %: at the default step (0.1 t_R) a pair contact (m* = m/2) lasts fewer steps than a
    // wall contact; measured e = 0.494, converging to 0.499 at a tenth of the step.
    CHECK(s.velocity(0).x == Approx(-0.25).epsilon(0.02));
    CHECK(s.velocity(0).x + s.velocity(1).x == Approx(0.0).margin(1e-12));
}

TEST_CASE("grains that have left the silo are not felt by the grain falling behind them") {
    // A and A' leave side by side through the open hole at once (they start just above the exit
    // plane, two diameters below the plate, overlapping by 0.2 r) and are removed; B, falling at
    // the same speed 0.05 mm behind A, would run into A's last position within two steps, before
    // the next neighbour build (their pair is still listed), and A and A' still overlap where
    // they were removed. B must fall freely: its velocity is v0 - g t to rounding.
    auto c = plate_config();
    c.recycle = false;
    Silo s(c);
    const double z_exit = -4 * r;  // Silo's exit plane: two diameters below the plate
    s.add_grain({-0.9 * r, 0, z_exit + 1e-5}, {0, 0, -1.0}, {}, r);                 // A
    s.add_grain({0.9 * r, 0, z_exit + 1e-5}, {0, 0, -1.0}, {}, r);                  // A'
    s.add_grain({-0.9 * r, 0, z_exit + 1e-5 + 2 * r + 5e-5}, {0, 0, -1.0}, {}, r);  // B
    s.set_open(true);
    for (int k = 0; k < 20; ++k) s.step();
    REQUIRE_FALSE(s.active(0));
    REQUIRE_FALSE(s.active(1));
    REQUIRE(s.active(2));
    // 1e-9: velocity Verlet integrates a constant force exactly; only rounding is left. A contact
    // with A's last position, or the removed pair's force, would change B's speed by far more.
    CHECK(s.velocity(2).z == Approx(-1.0 - c.g * s.time()).epsilon(1e-9));
    CHECK(s.velocity(2).x == 0.0);
    CHECK(s.force(2).z == Approx(-s.mass(2) * c.g).epsilon(1e-12));
}

TEST_CASE("a grain at rest on the plate has the Hertz overlap for its weight") {
    auto c = plate_config();
    Silo s(c);
    s.add_grain({0, 0, r}, {}, {}, r);
    s.run(0.3);  // the damping brings it to rest
    auto p = pair_props(c.material);
    double m = s.mass(0);
    // m g = (4/3) Y* sqrt(R*) dn^(3/2), R* = r against a wall.
    double dn = std::pow(3 * m * c.g / (4 * p.Ystar * std::sqrt(r)), 2.0 / 3.0);
    CHECK(r - s.position(0).z == Approx(dn).epsilon(1e-3));
    CHECK(std::abs(s.velocity(0).z) < 1e-6);
}

TEST_CASE("Coulomb sliding: v = v0 - mu g t, then rolling at 5/7 v0") {
    auto c = plate_config();
    c.material.mu_r = 0.0;
    Silo s(c);
    const double dn = rest_overlap(c);
    const double v0 = 0.5, mu = c.material.mu_s;
    s.add_grain({0, 0, r - dn}, {v0, 0, 0}, {}, r);
    const double t_star = 2 * v0 / (7 * mu * c.g);  // end of sliding for a solid sphere
    s.run(0.5 * t_star);
    // 1 %: the contact settles in its first steps (the spring loads before it slides).
    CHECK(s.velocity(0).x == Approx(v0 - mu * c.g * s.time()).epsilon(0.01));
    s.run(2.5 * t_star);
    CHECK(s.velocity(0).x == Approx(5.0 / 7.0 * v0).epsilon(0.01));
    // Rolling without slip on the floor: v + w x (-r z) = 0, so w_y r = v.
    CHECK(s.omega(0).y * r == Approx(s.velocity(0).x).epsilon(0.01));
}

TEST_CASE("CDT rolling friction decelerates a rolling sphere at (5/7) mu_r g") {
    auto c = plate_config();
    c.material.mu_r = 0.05;
    Silo s(c);
    const double dn = rest_overlap(c);
    const double v0 = 0.2;
    s.add_grain({0, 0, r - dn}, {v0, 0, 0}, {0, v0 / r, 0}, r);  // already rolling
    s.run(0.02);
    double v1 = s.velocity(0).x, t1 = s.time();
    s.run(0.1);
    double a = (s.velocity(0).x - v1) / (s.time() - t1);
    // Rolling: m a = -f, I a / r = f r - M, M = mu_r m g r  =>  a = -(5/7) mu_r g. 3 %: the
    // torque acts on the lever r while the contact is at r - dn (0.5 %) and CDT jitters.
    CHECK(a == Approx(-5.0 / 7.0 * 0.05 * c.g).epsilon(0.03));
}

TEST_CASE("an unsafe time step is refused with the safe one in the message") {
    SiloConfig c;
    c.dt = 1e-4;  // t_R is 2.7e-4 s: 37 %
    CHECK_THROWS_WITH(c.validate(), Catch::Contains("unsafe") && Catch::Contains("use"));
    c.dt = 0;
    CHECK(c.safe_dt() < 0.11 * c.rayleigh_time_s());
    SiloConfig bad;
    bad.D_m = 0.05;
    CHECK_THROWS_WITH(bad.validate(), Catch::Contains("smaller than the silo"));
    // Bounds that keep the grid and the step counts in range: a 1e300 mm silo would reach a
    // double-to-int conversion of its cell count (found by reading, not by a crash).
    SiloConfig wide;
    wide.silo_d_m = 1e297;
    CHECK_THROWS_WITH(wide.validate(), Catch::Contains("at most 1000 grain diameters"));
    SiloConfig fine;
    fine.dt = 1e-300;
    CHECK_THROWS_WITH(fine.validate(), Catch::Contains("below a thousandth of the safe step"));
    fine.dt = std::nan("");
    CHECK_THROWS_WITH(fine.validate(), Catch::Contains("dt must be >= 0"));
    fine.dt = 0.5 * fine.safe_dt();  // a smaller step than the default is allowed
    CHECK_NOTHROW(fine.validate());
}

TEST_CASE("a rained-in column packs at 0.58-0.62 in its interior") {
    SiloConfig c;
    c.silo_d_m = 0.024;  // 12 d
    c.D_m = 0.006;
    c.grains = 1300;  // a column of about 10 d
    c.seed = 3;
    c.threads = 2;
    Silo s(c);
    s.fill();
    double H = 0;
    for (std::size_t i = 0; i < s.size(); ++i) H = std::max(H, s.position(i).z);
    const double d = c.d_m;
    REQUIRE(H > 8 * d);
    // At least 2 d from the wall, the floor and the free surface (the top grain less 1 d).
    double phi = s.packing_fraction(0.5 * c.silo_d_m - 2 * d, 2 * d, H - 3 * d);
    INFO("packing " << phi << ", column height " << H / d << " d");
    CHECK(phi >= 0.58);
    CHECK(phi <= 0.62);
}

TEST_CASE(
    "a packed fill: every grain at once without overlap, fallen and settled, 0.58-0.62 inside") {
    // The LIGGGHTS deck's insert/pack, replicated: the grains start at rest at random in a tall
    // cylinder, none overlapping another, and fall for pack_fall_s before the settling test.
    SiloConfig c;
    c.silo_d_m = 0.024;  // 12 d, as the rained-in column above
    c.D_m = 0.006;
    c.grains = 1300;
    c.seed = 3;
    c.threads = 2;
    c.fill_mode = SiloConfig::FillMode::pack;
    Silo s(c);
    const double d = c.d_m, R = 0.5 * c.silo_d_m;
    bool checked = false;
    double min_gap = 1e9, z_top = 0, rho_max = 0;
    s.fill([&](double, int inserted) {
        if (checked) return;
        checked = true;
        // At the first report (0.01 s) every grain has fallen the same distance, so their
        // spacing is as inserted.
        CHECK(inserted == c.grains);
        for (std::size_t i = 0; i < s.size(); ++i) {
            const Vec3 p = s.position(i);
            z_top = std::max(z_top, p.z + s.radius(i));
            rho_max = std::max(rho_max, std::hypot(p.x, p.y) + s.radius(i));
            for (std::size_t j = i + 1; j < s.size(); ++j) {
                const Vec3 q = s.position(j);
                const double gap = std::sqrt((p.x - q.x) * (p.x - q.x) + (p.y - q.y) * (p.y - q.y) +
                                             (p.z - q.z) * (p.z - q.z)) -
                                   s.radius(i) - s.radius(j);
                min_gap = std::min(min_gap, gap);
            }
        }
    });
    REQUIRE(checked);
    CHECK(min_gap >= 0);  // no overlap: exact, the insertion tests every neighbour
    // Inside r < R - 1.05 r_max (no grain has touched another or the wall by 0.01 s, so none has
    // moved sideways).
    const auto region = c.pack_region();
    CHECK(region.r == Approx(R - 1.05 * 0.5 * d).epsilon(1e-12));
    CHECK(rho_max <= region.r + 1e-12);
    // About 20 % solid: 1300 grains need a cylinder of (1300 v)/(0.2 pi r^2) = 72.3 mm above
    // 2 d. The highest grain's top is within that (less the g t^2/2 = 0.5 mm fallen by 0.01 s)
    // and, with 1300 grains spread over it, within about 1 mm of it.
    const double z1 = region.z1;
    CHECK(region.z0 == Approx(2 * d).epsilon(1e-12));
    CHECK(z1 == Approx(2 * d + 0.0723).epsilon(1e-3));
    CHECK(z_top <= z1);
    CHECK(z_top > z1 - 1.5e-3);
    CHECK(s.time() >= c.pack_fall_s);
    const double m = s.mass(0);
    CHECK(s.kinetic_energy() < c.settle_ke_ratio * c.grains * m * c.g * d);
    double H = 0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        const Vec3 p = s.position(i);
        CHECK(p.z > 0);
        H = std::max(H, p.z);
    }
    REQUIRE(H > 8 * d);
    double phi = s.packing_fraction(R - 2 * d, 2 * d, H - 3 * d);
    INFO("packing " << phi << ", column height " << H / d << " d");
    CHECK(phi >= 0.58);
    CHECK(phi <= 0.62);
}

TEST_CASE("a small packed fill on two threads: inserted without overlap, fallen and settled") {
    // The packed fill's code on few grains, quick enough for the sanitizers' run, which leaves
    // the long packing tests above out (scripts/sanitize.sh).
    SiloConfig c;
    c.silo_d_m = 0.016;
    c.D_m = 0.006;
    c.grains = 200;
    c.seed = 4;
    c.threads = 2;
    c.min_grains_per_thread = 0;  // 200 grains: force the parallel loops
    c.fill_mode = SiloConfig::FillMode::pack;
    Silo s(c);
    bool checked = false;
    double min_gap = 1e9;
    s.fill([&](double, int inserted) {
        if (checked) return;
        checked = true;
        CHECK(inserted == c.grains);
        for (std::size_t i = 0; i < s.size(); ++i)
            for (std::size_t j = i + 1; j < s.size(); ++j) {
                const Vec3 p = s.position(i), q = s.position(j);
                min_gap = std::min(min_gap,
                                   std::sqrt((p.x - q.x) * (p.x - q.x) + (p.y - q.y) * (p.y - q.y) +
                                             (p.z - q.z) * (p.z - q.z)) -
                                       s.radius(i) - s.radius(j));
            }
    });
    REQUIRE(checked);
    CHECK(min_gap >= 0);
    CHECK(s.time() >= c.pack_fall_s);
    CHECK(s.kinetic_energy() < c.settle_ke_ratio * c.grains * s.mass(0) * c.g * c.d_m);
    std::size_t below_floor = 0;
    for (std::size_t i = 0; i < s.size(); ++i) below_floor += s.position(i).z <= 0;
    CHECK(below_floor == 0);
}

TEST_CASE("same seed: identical discharge, with 1, 2 and 3 threads") {
    // One thread does every pair straight into both grains; on two or three, each thread has a
    // range of grains and the pairs crossing between ranges go through slots. Every grain's sum
    // is taken in the same order, so the discharge and every grain's final position and velocity
    // must be equal to the last bit.
    // Without recycling, grains leave between neighbour builds and their rows must count for
    // nothing. (That case runs, but 300 grains are too few for it to catch a deliberately broken
    // zeroing of a removed grain's crossing slots: checked, it still passed.)
    const bool recycle = GENERATE(true, false);
    INFO("recycle: " << recycle);
    struct Result {
        std::vector<Silo::Sample> samples;
        std::vector<Vec3> x, v;
        std::vector<double> r;
    };
    auto run = [recycle](int threads) {
        SiloConfig c;
        c.silo_d_m = 0.02;
        c.D_m = 0.01;
        c.grains = 300;
        c.recycle = recycle;
        c.seed = 11;
        c.threads = threads;
        c.min_grains_per_thread =
            0;  // 300 grains: force the parallel loops, or nothing is compared
        c.max_settle_s = 0.1;
        Silo s(c);
        s.fill();
        Result res;
        res.samples = s.discharge(0.2, 200);
        s.snapshot(res.x, res.v, res.r);
        return res;
    };
    auto a = run(1), b = run(1), c2 = run(2), c3 = run(3);  // three: a range with two borders
    REQUIRE(a.samples.size() == b.samples.size());
    CHECK(a.samples.back().mass_out_kg > 0);  // it did flow
    REQUIRE(!a.x.empty());
    auto same_discharge = [&](const Result& o) {
        if (o.samples.size() != a.samples.size()) return false;
        for (std::size_t i = 0; i < a.samples.size(); ++i)
            if (a.samples[i].mass_out_kg != o.samples[i].mass_out_kg) return false;
        return true;
    };
    auto grains_differing = [&](const Result& o) {
        if (o.x.size() != a.x.size()) return a.x.size() + o.x.size();
        std::size_t differ = 0;
        for (std::size_t i = 0; i < a.x.size(); ++i)
            if (a.x[i].x != o.x[i].x || a.x[i].y != o.x[i].y || a.x[i].z != o.x[i].z ||
                a.v[i].x != o.v[i].x || a.v[i].y != o.v[i].y || a.v[i].z != o.v[i].z)
                ++differ;
        return differ;
    };
    CHECK(same_discharge(b));
    CHECK(same_discharge(c2));
    CHECK(same_discharge(c3));
    CHECK(grains_differing(b) == 0);
    CHECK(grains_differing(c2) == 0);
    CHECK(grains_differing(c3) == 0);
}

TEST_CASE("sorted in either cell order: identical discharge with 1 and 2 threads") {
    // From 512 grains the arrays are sorted by cell now and then, in order of z or of x (the cut
    // between the threads' ranges horizontal or vertical): grains are renumbered and their contact
    // histories follow. Either way one and two threads must compute the same, to the last bit.
    using Order = SiloConfig::SortOrder;
    const Order order = GENERATE(Order::z, Order::x);
    INFO("order: " << (order == Order::x ? "x" : "z"));
    auto run = [order](int threads, bool& by_x) {
        SiloConfig c;
        c.silo_d_m = 0.024;
        c.D_m = 0.01;
        c.grains = 600;
        c.seed = 5;
        c.threads = threads;
        c.min_grains_per_thread = 0;
        c.max_settle_s = 0.1;
        c.sort_order = order;
        Silo s(c);
        s.fill();
        auto m = s.discharge(0.1, 200);
        by_x = s.sorted_by_x();
        return m;
    };
    bool x1 = false, x2 = false;
    const auto a = run(1, x1), b = run(2, x2);
    CHECK(x1 == (order == Order::x));
    CHECK(x2 == x1);
    REQUIRE(a.size() == b.size());
    CHECK(a.back().mass_out_kg > 0);
    bool same = true;
    for (std::size_t i = 0; i < a.size(); ++i) same = same && a[i].mass_out_kg == b[i].mass_out_kg;
    CHECK(same);
}

// How many grains differ between two silos in position or velocity, to the last bit.
std::size_t grains_not_equal(const Silo& a, const Silo& b) {
    std::size_t differ = 0;
    for (std::size_t i = 0; i < a.size(); ++i) {
        const Vec3 p = a.position(i), q = b.position(i), v = a.velocity(i), w = b.velocity(i);
        differ += p.x != q.x || p.y != q.y || p.z != q.z || v.x != w.x || v.y != w.y || v.z != w.z;
    }
    return differ;
}

// 600 grains of 2 mm in a 24 mm silo with D = 10 mm, filled on two threads (below the 500 grains
// a thread at which siloflux would use one): a plan for two threads holds when it is returned.
Silo filled_for_two_threads(unsigned seed) {
    SiloConfig c;
    c.silo_d_m = 0.024;
    c.D_m = 0.01;
    c.grains = 600;
    c.seed = seed;
    c.threads = 2;
    c.min_grains_per_thread = 0;
    c.max_settle_s = 0.1;
    Silo filled(c);
    filled.fill();
    return filled;
}

TEST_CASE("a silo planned for two threads and continued on one computes what two threads do") {
    // On two threads the crossing pairs' shear histories are kept apart from the neighbour list;
    // a pass on one thread must first put them back, or those contacts restart with no history.
    // Filled on two threads (its plan holds then), copied, and each copy discharged: one on two
    // threads, one with the runtime's team cut to one. Exactly equal, to the last bit.
    omp_set_num_threads(2);
    Silo filled = filled_for_two_threads(7);
    Silo two = filled, one = filled;
    omp_set_num_threads(2);
    const auto a = two.discharge(0.1, 200);
    omp_set_num_threads(1);
    const auto b = one.discharge(0.1, 200);
    omp_set_num_threads(2);
    REQUIRE(a.size() == b.size());
    CHECK(a.back().mass_out_kg > 0);
    bool same = true;
    for (std::size_t i = 0; i < a.size(); ++i) same = same && a[i].mass_out_kg == b[i].mass_out_kg;
    CHECK(same);
    CHECK(grains_not_equal(two, one) == 0);
}

TEST_CASE(
    "a silo run on two threads, then one, then two again between two builds computes what two "
    "threads do") {
    // The team can shrink and grow between two calls (omp_set_num_threads, here; a thread limit;
    // a call from inside a parallel region), with no neighbour build between. The pass on one
    // thread takes the crossing pairs' histories back into the list and updates them there; back
    // on two threads they must be taken from the list again, not from the copy the plan made.
    // The settled, plugged silo moves too little to build its list in these steps (checked), and
    // its contacts' histories change every step, so a stale history changes the grains' state.
    omp_set_num_threads(2);
    Silo filled = filled_for_two_threads(5);
    Silo two = filled, mixed = filled;
    constexpr long n = 40;
    two.advance(3 * n);
    mixed.advance(n);
    omp_set_num_threads(1);
    mixed.advance(n);
    omp_set_num_threads(2);
    const long builds = mixed.neighbour_builds();
    mixed.advance(n);
    CHECK(mixed.neighbour_builds() ==
          filled.neighbour_builds());  // (no build: the case under test)
    CHECK(builds == filled.neighbour_builds());
    REQUIRE(two.steps() == mixed.steps());
    CHECK(grains_not_equal(two, mixed) == 0);
}

TEST_CASE(
    "on two threads, steps run many to a parallel region compute what steps run one by one do") {
    // advance() runs the steps between two serial passes (an outflow, a neighbour build) in one
    // parallel region, the threads meeting once a step; step() opens a region per pass. The same
    // passes on the same ranges: M(t) and every grain's state are equal to the last bit. 0.1 s of
    // discharge through D = 5 d has outflows and builds, so both ways of leaving a region are
    // taken.
    omp_set_num_threads(2);
    Silo filled = filled_for_two_threads(11);
    filled.set_open(true);
    Silo many = filled, single = filled;
    const long n = static_cast<long>(std::llround(0.1 / filled.dt()));
    const long builds0 = many.neighbour_builds(), regions0 = many.steps_in_regions();
    many.advance(n);
    for (long k = 0; k < n; ++k) single.step();
    CHECK(many.steps() == single.steps());
    CHECK(many.grains_out() > 0);
    CHECK(many.neighbour_builds() > builds0);
    CHECK(many.steps_in_regions() - regions0 > n / 2);  // (the path under test was taken)
    CHECK(single.steps_in_regions() == filled.steps_in_regions());
    CHECK(many.mass_out_kg() == single.mass_out_kg());
    CHECK(many.time() == single.time());
    CHECK(grains_not_equal(many, single) == 0);
}

TEST_CASE(
    "the sort takes the cell order with the smaller cut: x in a squat column, z in a tall one") {
    // A horizontal cut has the silo's section, pi R^2; a vertical one through the axis 2 R H.
    // 600 grains of 2 mm stand about 2 d in a 30 mm silo (x) and about 18 d in a 12 mm one (z);
    // both far from the crossover at H = (pi / 2) R, so the raining and the flow do not matter.
    auto sorted_by_x = [](double silo_d_m) {
        SiloConfig c;
        c.silo_d_m = silo_d_m;
        c.D_m = 0.006;
        c.grains = 600;
        c.seed = 2;
        c.max_settle_s = 0.1;
        Silo s(c);
        s.fill();
        s.discharge(0.15, 100);
        return s.sorted_by_x();
    };
    CHECK(sorted_by_x(0.030));
    CHECK_FALSE(sorted_by_x(0.012));
}

TEST_CASE(
    "M(t) ends with the mass that left in all, also when the discharge is not whole sampling "
    "intervals") {
    // 0.1037 s at 100 Hz: ten intervals and a part one. The samples come every interval from t = 0,
    // and one more at the end, which is the mass the silo counts as out (the grains of the part
    // interval were missing from M(t) before). The times are sums of the step: equal to rounding.
    Silo s(small_silo(4));
    s.fill();
    Silo w = s;  // (for the whole number of intervals, below)
    const double t_open = s.time(), m_open = s.mass_out_kg();
    const auto m = s.discharge(0.1037, 100);
    const long per = std::llround(0.01 / s.dt()), total = std::llround(0.1037 / s.dt());
    REQUIRE(total % per != 0);  // (the case under test)
    REQUIRE(m.size() ==
            static_cast<std::size_t>(total / per) + 2);  // t = 0, the intervals, the end
    for (std::size_t i = 0; i + 1 < m.size(); ++i)
        CHECK(m[i].t_s == Approx(static_cast<double>(i * per) * s.dt()));
    CHECK(m.back().t_s == Approx(s.time() - t_open).margin(1e-12));
    CHECK(m.back().t_s == Approx(static_cast<double>(total) * s.dt()));
    CHECK(m.back().mass_out_kg == s.mass_out_kg() - m_open);
    CHECK(m.back().mass_out_kg > 0);
    // A whole number of intervals: no sample twice at the end.
    const auto mw = w.discharge(static_cast<double>(3 * per) * w.dt(), 100);
    CHECK(mw.size() == 4);
}

TEST_CASE(
    "the neighbour builds' wall time is summed, a part of the run's, and copied with the silo") {
    // bench_dem_threads reports the builds' share of a run from it. Bounds, not a value: a build of
    // 300 grains takes microseconds to a millisecond, as the machine goes.
    Silo s(small_silo(5));
    REQUIRE(s.neighbour_build_seconds() == 0);
    s.fill();
    const double b0 = s.neighbour_build_seconds();
    const long n0 = s.neighbour_builds();
    REQUIRE(n0 > 0);
    CHECK(b0 > 0);
    Silo copy = s;
    CHECK(copy.neighbour_build_seconds() == b0);
    const auto t0 = std::chrono::steady_clock::now();
    s.discharge(0.05, 100);
    const double wall =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    REQUIRE(s.neighbour_builds() > n0);
    CHECK(s.neighbour_build_seconds() > b0);
    CHECK(s.neighbour_build_seconds() - b0 <= wall);
}

TEST_CASE("aperture fields: the level-set solid fraction recovers a sphere's slab volume") {
    // One grain of d = 2 mm inside a 20 mm aperture, at several heights in the puck: the summed
    // solid fraction times the cell volume against the exact slab pi (r^2 h - h^3/12 - z^2 h).
    // 1 %: Kempe's corner formula on half-size sub-cells reads 0.4-0.9 % low (measured).
    const double d = 2e-3, rr = 1e-3, D = 20e-3, h = d / 10;
    for (double z : {0.0, 0.3e-3, 0.6e-3, 0.9e-3}) {
        ApertureFields f(D, d);
        f.add_snapshot(0.0, {{0.37e-3, 0.11e-3, z}}, {{0, 0, -2.0}}, {rr});
        auto res = f.result(-1, 1);
        REQUIRE(res.snapshots == 1);
        double vol = res.phi_A * res.area_m2 * h;
        double exact = M_PI * ((rr * rr - z * z) * h - h * h * h / 12);
        INFO("z = " << z);
        CHECK(vol == Approx(exact).epsilon(0.01));
        // A single grain: the phase-averaged velocity is its own, and the flux is phi u.
        CHECK(res.u_phase_A == Approx(2.0));
        CHECK(res.uphi_A == Approx(2.0 * res.phi_A));
    }
    // Outside the time interval nothing counts.
    ApertureFields f(D, d);
    f.add_snapshot(5.0, {{0, 0, 0}}, {{0, 0, -1}}, {rr});
    CHECK(f.result(0, 1).snapshots == 0);
}

TEST_CASE(
    "aperture fields: the snapshot of the grains that reach the layer gives the fields of "
    "the whole silo's") {
    // A filled silo, opened and run a little: its snapshot restricted to the grains that reach
    // the aperture's layer (what a run takes at 20 Hz) gives the same fields, bit for bit, as the
    // snapshot of every grain, and leaves most grains out.
    SiloConfig c;
    c.silo_d_m = 30e-3, c.D_m = 12e-3, c.grains = 1500, c.seed = 4, c.threads = 1;
    Silo s(c);
    s.fill();
    s.set_open(true);
    s.run(0.05);
    ApertureFields all(c.D_m, c.d_m), near(c.D_m, c.d_m);
    std::vector<Vec3> x, v;
    std::vector<double> r;
    s.snapshot(x, v, r);
    const std::size_t every = x.size();
    all.add_snapshot(0.0, x, v, r);
    s.snapshot(x, v, r, [&](Vec3 p, double rad) { return near.reaches(p, rad); });
    REQUIRE(x.size() > 0);
    CHECK(x.size() < every / 5);
    near.add_snapshot(0.0, x, v, r);
    const auto a = all.result(-1, 1), b = near.result(-1, 1);
    CHECK(a.phi_A > 0);
    CHECK(a.phi_A == b.phi_A);
    CHECK(a.uphi_A == b.uphi_A);
    CHECK(a.u_phase_A == b.u_phase_A);
    CHECK(a.phi_r == b.phi_r);
    CHECK(a.u_r == b.u_r);
}
