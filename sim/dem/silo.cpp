// The mini-DEM's silo: its configuration, the grains, and the protocol of a run (fill, settle,
// open, discharge, sample), in the order of docs/dem.md's Protocol section. The contact model is
// contact.hpp and walls.hpp; the neighbour list neighbours.cpp; the force pass forces.cpp; the
// thread plan thread_plan.cpp; the time step integrator.cpp.
#include "sim/dem/silo.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <thread>

#ifdef _OPENMP
#include <omp.h>
#endif

#include "sim/dem/hot.hpp"

namespace siloflux::sim::dem {

// ---- set-up --------------------------------------------------------------------------------

Silo::Silo(SiloConfig config) : cfg_(config), rng_(config.seed) {
    cfg_.validate();
    props_ = pair_props(cfg_.material);
    dt_ = cfg_.dt > 0 ? cfg_.dt : cfg_.safe_dt();
    R_cyl_ = 0.5 * cfg_.silo_d_m;
    R_hole_ = 0.5 * cfg_.D_m;
    skin_ = cfg_.skin_d * cfg_.d_m;
    z_out_ = cfg_.exit_z();
#ifdef _OPENMP
    omp_set_num_threads(cfg_.threads);
    omp_set_dynamic(0);  // a team of the size team() says, not fewer at the runtime's choice
#endif
}

int Silo::add_grain(Vec3 p, Vec3 v, Vec3 w, double r) {
    auto push = [](std::vector<double>& a, double value) { a.push_back(value); };
    push(x_, p.x), push(y_, p.y), push(z_, p.z);
    motion_.push_back({v.x, v.y, v.z, w.x, w.y, w.z});
    load_.push_back({});
    double m = cfg_.material.rho * 4.0 / 3.0 * M_PI * r * r * r;
    push(r_, r), push(m_, m);
    active_.push_back(1);
    id_.push_back(static_cast<std::int64_t>(id_.size()) + 1);
    x0_.push_back(p.x), y0_.push_back(p.y), z0_.push_back(p.z);
    for (int k = 0; k < 3; ++k) wall_xi_.push_back({});
    rebuild_ = true;
    forces_valid_ = false;
    return static_cast<int>(x_.size()) - 1;
}

// Room for n grains in every per-grain array, allocated once: grown a grain at a time, each array
// doubled its capacity, and a silo of 10^5 grains held 131,072 of each (docs/dem.md, "Scale").
void Silo::reserve_grains(std::size_t n) {
    each_state_array([n](auto& a, PerGrain per) {
        if (per != PerGrain::one_if_sized) a.reserve(elements(per) * n);
    });
}

void Silo::set_open(bool open) {
    open_ = open;
    forces_valid_ = false;
}

double Silo::draw_radius(std::mt19937_64& rng) const {
    if (cfg_.d_std_m <= 0) return 0.5 * cfg_.d_m;
    std::normal_distribution<double> nd(cfg_.d_m, cfg_.d_std_m);
    double d;
    do d = nd(rng);
    while (std::abs(d - cfg_.d_m) > 3.0 * cfg_.d_std_m);
    return 0.5 * d;
}

double Silo::bed_height() const {
    // From the mass in the silo at the packing of a poured column: stable while grains fall.
    double V = 0;
    for (std::size_t i = 0; i < x_.size(); ++i)
        if (active_[i] && z_[i] > 0) V += m_[i] / cfg_.material.rho;
    return V / (0.6 * M_PI * R_cyl_ * R_cyl_);
}

bool Silo::place_on_top(std::size_t i) {
    std::uniform_real_distribution<double> u(0.0, 1.0);
    const double r = r_[i], Rmax = R_cyl_ - r - 0.05 * cfg_.d_m;
    const double z0 = bed_height() + 3.0 * cfg_.d_m;
    const double reach =
        2.0 * cfg_.max_radius() + skin_;  // grains lower than z0 - reach are too far
    for (int attempt = 0; attempt < 50; ++attempt) {
        double a = 2 * M_PI * u(rng_), s = Rmax * std::sqrt(u(rng_));
        Vec3 p{s * std::cos(a), s * std::sin(a), z0 + 2.0 * cfg_.d_m * u(rng_)};
        bool free = true;
        for (std::size_t j = 0; j < x_.size() && free; ++j) {
            if (j == i || !active_[j] || z_[j] < z0 - reach) continue;
            // A skin's clearance: the grain is in nobody's neighbour list until the next build.
            double dx = p.x - x_[j], dy = p.y - y_[j], dz = p.z - z_[j], c = r + r_[j] + skin_;
            free = dx * dx + dy * dy + dz * dz > c * c;
        }
        if (!free) continue;
        x_[i] = p.x, y_[i] = p.y, z_[i] = p.z;
        motion_[i] = {0, 0, -0.5, 0, 0, 0};
        load_[i] = {};
        return true;
    }
    return false;
}

double Silo::kinetic_energy() const {
    double e = 0;
    for (std::size_t i = 0; i < x_.size(); ++i) {
        if (!active_[i]) continue;
        const Motion& u = motion_[i];
        e += 0.5 * m_[i] * (u.vx * u.vx + u.vy * u.vy + u.vz * u.vz);
        e += 0.5 / inv_inertia(i) * (u.wx * u.wx + u.wy * u.wy + u.wz * u.wz);
    }
    return e;
}

// ---- the protocol --------------------------------------------------------------------------

int Silo::insert_layer(int count, double z0, std::mt19937_64& rng) {
    // A jittered square lattice over the cross-section: its points never overlap each other,
    // and the layer is above everything else.
    const double rmax = cfg_.max_radius(), a = 2.0 * rmax * 1.08;
    std::uniform_real_distribution<double> jit(-0.02 * a, 0.02 * a), u(0.0, 1.0);
    std::vector<Vec3> spots;
    const double lim = R_cyl_ - rmax - 0.03 * cfg_.d_m;
    for (double px = -lim; px <= lim; px += a)
        for (double py = -lim; py <= lim; py += a)
            if (px * px + py * py <= lim * lim) spots.push_back({px, py, z0});
    std::shuffle(spots.begin(), spots.end(), rng);
    int n = std::min<int>(count, static_cast<int>(spots.size()));
    for (int k = 0; k < n; ++k) {
        Vec3 p = spots[static_cast<std::size_t>(k)];
        p.x += jit(rng), p.y += jit(rng), p.z += 0.3 * rmax * u(rng);
        add_grain(p, {0.02 * (u(rng) - 0.5), 0.02 * (u(rng) - 0.5), -0.5}, {}, draw_radius(rng));
    }
    return n;
}

// The LIGGGHTS deck's fill (apps/liggghts.cpp): every grain at once, at rest, at random without
// overlap, wholly inside pack_region(). As insert/pack, 1000 tries per grain.
void Silo::insert_pack(std::mt19937_64& rng) {
    const auto [r_ins, z0, z1] = cfg_.pack_region();
    // Placed grains in cells of 2 r_max: a new one can overlap only those in its 27 cells.
    const double c = 2 * cfg_.max_radius();
    const int nxy = static_cast<int>(std::ceil(2 * r_ins / c)) + 1,
              nz = static_cast<int>(std::ceil((z1 - z0) / c)) + 1;
    std::vector<std::vector<int>> cells(static_cast<std::size_t>(nxy) * nxy * nz);
    auto cell = [&](double v, double lo, int n) {
        return std::clamp(static_cast<int>((v - lo) / c), 0, n - 1);
    };
    std::uniform_real_distribution<double> u(0.0, 1.0);
    for (int k = 0; k < cfg_.grains; ++k) {
        const double r = draw_radius(rng);
        bool placed = false;
        for (int attempt = 0; attempt < 1000 && !placed; ++attempt) {
            const double a = 2 * M_PI * u(rng), rho = (r_ins - r) * std::sqrt(u(rng));
            const Vec3 p{rho * std::cos(a), rho * std::sin(a), z0 + r + (z1 - z0 - 2 * r) * u(rng)};
            const int cx = cell(p.x, -r_ins, nxy), cy = cell(p.y, -r_ins, nxy),
                      cz = cell(p.z, z0, nz);
            bool free = true;
            for (int ez = std::max(0, cz - 1); ez <= std::min(nz - 1, cz + 1) && free; ++ez)
                for (int ey = std::max(0, cy - 1); ey <= std::min(nxy - 1, cy + 1) && free; ++ey)
                    for (int ex = std::max(0, cx - 1); ex <= std::min(nxy - 1, cx + 1) && free;
                         ++ex)
                        for (int j : cells[(static_cast<std::size_t>(ez) * nxy + ey) * nxy + ex]) {
                            const auto jj = static_cast<std::size_t>(j);
                            const double dx = p.x - x_[jj], dy = p.y - y_[jj], dz = p.z - z_[jj],
                                         rr = r + r_[jj];
                            if (dx * dx + dy * dy + dz * dz < rr * rr) {
                                free = false;
                                break;
                            }
                        }
            if (!free) continue;
            const int i = add_grain(p, {}, {}, r);
            cells[(static_cast<std::size_t>(cz) * nxy + cy) * nxy + cx].push_back(i);
            placed = true;
        }
        if (!placed)
            throw std::runtime_error(
                fmt::format("the packed fill found no room for grain {} of {} in 1000 tries", k + 1,
                            cfg_.grains));
    }
}

void Silo::fill(const std::function<void(double, int)>& progress) {
    set_open(false);
    std::mt19937_64 rng(cfg_.seed * 0x9E3779B97F4A7C15ULL + 1);
    const double d = cfg_.d_m, rmax = cfg_.max_radius();
    double H_bed = cfg_.grains * (cfg_.material.rho * 4.0 / 3.0 * M_PI * 0.125 * d * d * d) /
                   (cfg_.material.rho * 0.6 * M_PI * R_cyl_ * R_cyl_);
    const double z_ins = 1.2 * H_bed + 6.0 * d;
    const bool pack = cfg_.fill_mode == SiloConfig::FillMode::pack;
    reserve_grains(x_.size() + static_cast<std::size_t>(cfg_.grains));
    int inserted = 0;
    double last_report = -1;
    double t_last_insert = 0;
    if (pack) {
        insert_pack(rng);
        inserted = cfg_.grains;
        t_last_insert = t_;
    }
    while (inserted < cfg_.grains) {
        bool clear = true;
        for (std::size_t i = 0; i < x_.size() && clear; ++i)
            clear = !active_[i] || z_[i] < z_ins - 2.4 * rmax;
        if (clear) {
            inserted += insert_layer(cfg_.grains - inserted, z_ins, rng);
            t_last_insert = t_;
        }
        step();
        if (progress && t_ - last_report > 0.01) {
            progress(t_, inserted);
            last_report = t_;
        }
        if (t_ > 60.0)
            throw std::runtime_error("filling did not finish within 60 s of simulated time");
    }
    // Settle: until the kinetic energy is small (and at least the free-fall time has passed).
    const double m = cfg_.material.rho * 4.0 / 3.0 * M_PI * 0.125 * d * d * d;
    const double threshold = cfg_.settle_ke_ratio * cfg_.grains * m * cfg_.g * d;
    const double t_fall = pack ? cfg_.pack_fall_s : std::sqrt(2.0 * z_ins / cfg_.g);
    const double t_end = t_last_insert + std::max(cfg_.max_settle_s, pack ? cfg_.pack_fall_s : 0.0);
    while (t_ < t_end) {
        run(0.01);
        if (progress && t_ - last_report > 0.01) {
            progress(t_, inserted);
            last_report = t_;
        }
        if (t_ - t_last_insert > t_fall && kinetic_energy() < threshold) break;
    }
}

void Silo::snapshot_of(std::vector<Vec3>& x, std::vector<Vec3>& v, std::vector<double>& r,
                       std::vector<std::int64_t>* id,
                       const std::function<bool(Vec3, double)>& keep) const {
    x.clear(), v.clear(), r.clear();
    if (id) id->clear();
    for (std::size_t i = 0; i < x_.size(); ++i) {
        if (!active_[i] || (keep && !keep(position(i), r_[i]))) continue;
        x.push_back(position(i));
        v.push_back(velocity(i));
        r.push_back(r_[i]);
        if (id) id->push_back(id_[i]);
    }
}

void Silo::snapshot(std::vector<Vec3>& x, std::vector<Vec3>& v, std::vector<double>& r,
                    std::vector<std::int64_t>& id) const {
    snapshot_of(x, v, r, &id, {});
}

void Silo::snapshot(std::vector<Vec3>& x, std::vector<Vec3>& v, std::vector<double>& r) const {
    snapshot_of(x, v, r, nullptr, {});
}

void Silo::snapshot(std::vector<Vec3>& x, std::vector<Vec3>& v, std::vector<double>& r,
                    const std::function<bool(Vec3, double)>& keep) const {
    snapshot_of(x, v, r, nullptr, keep);
}

std::vector<Silo::Sample> Silo::discharge(double seconds, double rate_hz,
                                          const std::function<void(double, double)>& progress,
                                          const std::function<void(double)>& snapshot,
                                          double snapshot_hz,
                                          const std::function<void(const DischargeAt&)>& after,
                                          const DischargeAt* from) {
    if (!(seconds > 0)) throw std::invalid_argument("discharge time must be > 0 s");
    if (!(rate_hz >= 1 && rate_hz <= 1.0 / dt_))
        throw std::invalid_argument(
            fmt::format("output rate must be 1 Hz to 1/dt, not {}", rate_hz));
    // (Resumed: the state is the moment's, open and with its forces, as the run had it.)
    if (!from) set_open(true);
    const double t0 = from ? from->t0 : t_;
    const double m0 = from ? from->m0 : mass_out_;
    std::vector<Sample> out;
    if (!from) out.push_back({0.0, 0.0});
    const long per = std::max(1L, static_cast<long>(std::llround(1.0 / (rate_hz * dt_))));
    const long total = static_cast<long>(std::llround(seconds / dt_));
    const long snap = std::max(1L, static_cast<long>(std::llround(1.0 / (snapshot_hz * dt_))));
    for (long k = from ? from->step : 0; k < total;) {
        // To the next step that is sampled or snapshot (or the last).
        long next = std::min(total, (k / per + 1) * per);
        if (snapshot) next = std::min(next, (k / snap + 1) * snap);
        advance(next - k);
        k = next;
        // Every interval, and the end when the discharge is not a whole number of intervals: the
        // grains that left in the last part interval belong in M(t) too.
        if (k % per == 0 || k == total) {
            out.push_back({t_ - t0, mass_out_ - m0});
            if (progress) progress(t_ - t0, mass_out_ - m0);
        }
        if (snapshot && k % snap == 0) snapshot(t_ - t0);
        if (after) after(DischargeAt{k, t0, m0});
    }
    return out;
}

double Silo::packing_fraction(double rmax, double zlo, double zhi, int points) const {
    std::mt19937_64 rng(12345);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    // Grains near the region, in a coarse grid for the look-up.
    const double c = 2.0 * cfg_.max_radius();
    std::vector<std::size_t> near;
    for (std::size_t i = 0; i < x_.size(); ++i)
        if (active_[i] && z_[i] > zlo - c && z_[i] < zhi + c) near.push_back(i);
    const int nxy = static_cast<int>(std::ceil(2 * R_cyl_ / c)) + 2;
    const int nzz = static_cast<int>(std::ceil((zhi - zlo + 2 * c) / c)) + 1;
    std::vector<std::vector<std::size_t>> grid(static_cast<std::size_t>(nxy) * nxy * nzz);
    auto key = [&](double x, double y, double z) -> long {
        int a = static_cast<int>((x + R_cyl_ + c) / c), b = static_cast<int>((y + R_cyl_ + c) / c),
            e = static_cast<int>((z - zlo + c) / c);
        if (a < 0 || b < 0 || e < 0 || a >= nxy || b >= nxy || e >= nzz) return -1;
        return (static_cast<long>(e) * nxy + b) * nxy + a;
    };
    for (auto i : near)
        if (auto k = key(x_[i], y_[i], z_[i]); k >= 0)
            grid[static_cast<std::size_t>(k)].push_back(i);
    int inside = 0;
    for (int p = 0; p < points; ++p) {
        double a = 2 * M_PI * u(rng), s = rmax * std::sqrt(u(rng));
        double px = s * std::cos(a), py = s * std::sin(a), pz = zlo + (zhi - zlo) * u(rng);
        bool hit = false;
        for (int dz = -1; dz <= 1 && !hit; ++dz)
            for (int dy = -1; dy <= 1 && !hit; ++dy)
                for (int dx = -1; dx <= 1 && !hit; ++dx) {
                    long k = key(px + dx * c, py + dy * c, pz + dz * c);
                    if (k < 0) continue;
                    for (auto i : grid[static_cast<std::size_t>(k)]) {
                        double ex = px - x_[i], ey = py - y_[i], ez = pz - z_[i];
                        if (ex * ex + ey * ey + ez * ez < r_[i] * r_[i]) {
                            hit = true;
                            break;
                        }
                    }
                }
        inside += hit;
    }
    return static_cast<double>(inside) / points;
}

}  // namespace siloflux::sim::dem
