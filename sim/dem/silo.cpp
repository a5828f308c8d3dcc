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

#if defined(__x86_64__) || defined(__i386__)
#include <cpuid.h>
#endif

#ifdef _OPENMP
#include <omp.h>
#endif

// The hot loops (forces, neighbour build, step) are compiled twice, for x86-64-v3 (AVX2, FMA) and
// for the x86-64 baseline; the one to run is chosen when the program loads, by what the CPU has.
// The gain is the fused multiply-adds: one thread on 4000 grains ran 1.04-1.17x (median 1.12, four
// alternated pairs) the baseline's speed, the clones without FMA (-ffp-contract=off) 0.86-1.08x.
// So M(t) for a seed is identical between runs on one CPU kind (and any thread count), not between
// a CPU with FMA and one without. Left out under clang (the fuzzers and clang-tidy).
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define SILOFLUX_HOT __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define SILOFLUX_HOT
#endif
// The loops of the kernel, the scan and the step have no dependence between iterations (their
// writes go to distinct slots): tell GCC, which otherwise cannot prove it through the index arrays.
#if defined(__GNUC__) && !defined(__clang__)
#define SILOFLUX_IVDEP _Pragma("GCC ivdep")
#else
#define SILOFLUX_IVDEP
#endif

namespace siloflux::sim::dem {

namespace {
// Whether the CPU has PREFETCHW (x86: CPUID 0x80000001, ECX bit 8), which asks for a line to be
// written: the line comes with the other cores' copies dropped. Without -mprfchw (the build does
// not assume the CPU) GCC turns a write prefetch into a read one, after which the first store
// still waits for the other core to drop its copy.
bool has_prefetchw() {
#if defined(__x86_64__) || defined(__i386__)
    unsigned a = 0, b = 0, c = 0, d = 0;
    return __get_cpuid(0x80000001u, &a, &b, &c, &d) && (c & bit_PRFCHW) != 0;
#else
    return false;
#endif
}
const bool prefetchw_ok = has_prefetchw();

inline void prefetch_write(const char* p) {
#if defined(__x86_64__) || defined(__i386__)
    if (prefetchw_ok) {
        asm volatile("prefetchw %0" : : "m"(*p));
        return;
    }
#endif
    __builtin_prefetch(p, 1, 3);
}

// Asks for the cache lines of a few memory regions ahead of their use, a given number of lines
// at a time (so that the requests overlap the work between two calls, rather than filling the
// core's queue of misses at once). Only a hint: nothing depends on it but the time.
class LinePrefetcher {
  public:
    void add(const void* p, std::size_t bytes, bool write) {
        if (n_ < regions_.size() && bytes > 0)
            regions_[n_++] = {static_cast<const char*>(p), bytes, write};
    }
    void issue(int lines) {
        for (; lines > 0 && at_ < n_; --lines) {
            const Region& r = regions_[at_];
            if (r.write)
                prefetch_write(r.p + off_);
            else
                __builtin_prefetch(r.p + off_, 0, 3);
            off_ += 64;
            if (off_ >= r.bytes) ++at_, off_ = 0;
        }
    }

  private:
    struct Region {
        const char* p;
        std::size_t bytes;
        bool write;
    };
    std::array<Region, 16> regions_{};
    std::size_t n_ = 0, at_ = 0, off_ = 0;
};
}  // namespace

// ---- configuration -------------------------------------------------------------------------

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
    if (!(d_std_m >= 0 && d_std_m < 0.3 * d_m))
        throw std::invalid_argument(fmt::format("d std must be 0 to 0.3 d ({:g} mm), not {:g} mm",
                                                0.3 * d_m * 1e3, d_std_m * 1e3));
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
    if (!(pack_fall_s > 0 && pack_fall_s <= 60))
        throw std::invalid_argument(
            fmt::format("the packed fill's fall time must be 0 to 60 s, not {}", pack_fall_s));
    if (!(skin_d > 0 && skin_d <= 2)) throw std::invalid_argument("skin must be 0 to 2 d");
    if (!(dt_fraction > 0 && dt_fraction <= max_dt_fraction))
        throw std::invalid_argument(
            fmt::format("dt fraction must be 0 to {}, not {}", max_dt_fraction, dt_fraction));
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

// The threads the passes run on: one unless parallel(); else the team the runtime gives a region
// (the count set by omp_set_num_threads, within OMP_THREAD_LIMIT, and one inside a region already
// at the nesting limit). The threads' ranges are planned for exactly this many: a smaller team
// would leave ranges undone.
int Silo::team() const {
#ifdef _OPENMP
    if (!parallel() || omp_get_active_level() >= omp_get_max_active_levels()) return 1;
    return std::max(1, std::min(omp_get_max_threads(), omp_get_thread_limit()));
#else
    return 1;
#endif
}

std::pair<std::size_t, std::size_t> Silo::span(std::size_t t, std::size_t nt) const {
    const std::size_t N = x_.size();
    if (range_start_.size() == nt + 1 && range_start_.back() == N)
        return {range_start_[t], range_start_[t + 1]};
    return {N * t / nt, N * (t + 1) / nt};
}

// Runs f(t, b, e) on each thread t of the team, over its span [b, e): a pass over the grains
// in which each thread takes the grains whose lines it has in its cache from the force pass.
template <class F>
void Silo::on_spans(F&& f) {
    const int nt = team();
#pragma omp parallel num_threads(nt) if (nt > 1)
    {
        std::size_t t = 0;
#ifdef _OPENMP
        t = static_cast<std::size_t>(omp_get_thread_num());
#endif
        const auto [b, e] = span(t, static_cast<std::size_t>(nt));
        f(t, b, e);
    }
}

int Silo::add_grain(Vec3 p, Vec3 v, Vec3 w, double r) {
    auto push = [](std::vector<double>& a, double value) { a.push_back(value); };
    push(x_, p.x), push(y_, p.y), push(z_, p.z);
    push(vx_, v.x), push(vy_, v.y), push(vz_, v.z);
    push(wx_, w.x), push(wy_, w.y), push(wz_, w.z);
    for (auto* a : {&fx_, &fy_, &fz_, &tx_, &ty_, &tz_}) a->push_back(0.0);
    double m = cfg_.material.rho * 4.0 / 3.0 * M_PI * r * r * r;
    push(r_, r), push(m_, m), push(inv_m_, 1.0 / m), push(inv_I_, 1.0 / (0.4 * m * r * r));
    active_.push_back(1);
    x0_.push_back(p.x), y0_.push_back(p.y), z0_.push_back(p.z);
    for (int k = 0; k < 3; ++k) wall_xi_.push_back({});
    rebuild_ = true;
    forces_valid_ = false;
    return static_cast<int>(x_.size()) - 1;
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

// ---- neighbours ----------------------------------------------------------------------------

SILOFLUX_HOT void Silo::build_neighbours() {
    // Its wall time is summed (two clock reads a build, one build in about 20 steps): the share of
    // a run the builds take, and how well they scale, is what bench_dem_threads reports.
    struct Timer {
        double& sum;
        std::chrono::steady_clock::time_point t0 = std::chrono::steady_clock::now();
        ~Timer() {
            sum += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        }
    } timer{build_s_};
    sync_cross_history();
    const std::size_t N = x_.size();
    ++builds_;
    rebuild_ = false;
    // Each pass over the grains goes by the threads' ranges of the force pass (span), so a thread
    // reads and writes the lines that are in its cache already; a serial pass, or an even split by
    // index, would move the other range's lines to this core and back at every build.
    const auto nts = static_cast<std::size_t>(team());
    std::vector<Extent> extent(nts);
    on_spans([&](std::size_t t, std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i)
            if (active_[i])
                extent[t].hi = std::max(extent[t].hi, z_[i]),
                extent[t].lo = std::min(extent[t].lo, z_[i]);
    });
    double zmax = 0, zmin = std::numeric_limits<double>::max();
    for (const Extent& x : extent) zmax = std::max(zmax, x.hi), zmin = std::min(zmin, x.lo);
    zmin = std::min(zmin, zmax);
    cell_ = 2.0 * cfg_.max_radius() + skin_;
    gx0_ = gy0_ = -R_cyl_ - cell_;
    gz0_ = z_out_ - cell_;
    nx_ = ny_ = static_cast<int>(std::ceil((2 * R_cyl_ + 2 * cell_) / cell_)) + 1;
    nz_ = static_cast<int>(std::ceil((zmax - gz0_ + cell_) / cell_)) + 1;
    const std::size_t ncell = static_cast<std::size_t>(nx_) * ny_ * nz_;
    auto cell_xyz = [&](std::size_t i) {
        return std::array<std::size_t, 3>{
            static_cast<std::size_t>(
                std::clamp(static_cast<int>((x_[i] - gx0_) / cell_), 0, nx_ - 1)),
            static_cast<std::size_t>(
                std::clamp(static_cast<int>((y_[i] - gy0_) / cell_), 0, ny_ - 1)),
            static_cast<std::size_t>(
                std::clamp(static_cast<int>((z_[i] - gz0_) / cell_), 0, nz_ - 1))};
    };
    const auto nx = static_cast<std::size_t>(nx_), ny = static_cast<std::size_t>(ny_),
               nz = static_cast<std::size_t>(nz_);
    auto cell_of = [&](std::size_t i) {
        const auto c = cell_xyz(i);
        return (c[2] * ny + c[1]) * nx + c[0];
    };
    if (N >= sort_min_grains && builds_ - last_sort_ >= sort_every_builds) {
        // The threads' ranges are contiguous in the sorted order, so the cut between two ranges
        // is a plane across the column: horizontal if the cells go in order of z (then y, x),
        // vertical if in order of x (then y, z). The pairs across a cut cost the most per pair:
        // their grains' cache lines go from one core to the other every step (80-280 ns a line on
        // this project's machines, as the host places them). So the order with the smaller cut is
        // taken: a horizontal cut has the silo's section, pi R^2; a vertical one through the axis 2
        // R H, with H the height the grains span. The choice depends on the grains alone, never on
        // the thread count, so one thread and several still compute the same.
        using Order = SiloConfig::SortOrder;
        sorted_by_x_ =
            cfg_.sort_order == Order::x || (cfg_.sort_order == Order::automatic &&
                                            2.0 * R_cyl_ * (zmax - zmin) < M_PI * R_cyl_ * R_cyl_);
        std::vector<std::size_t> key(N);
        auto x_major = [&](std::size_t i) {
            const auto c = cell_xyz(i);
            return (c[0] * ny + c[1]) * nz + c[2];
        };
        for (std::size_t i = 0; i < N; ++i)  // inactive last
            key[i] = !active_[i] ? ncell : sorted_by_x_ ? x_major(i) : cell_of(i);
        sort_grains(key);
        last_sort_ = builds_;
    }
    cell_start_.assign(ncell + 1, 0);
    std::vector<std::size_t> cell_idx(N);
    on_spans([&](std::size_t, std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i) cell_idx[i] = active_[i] ? cell_of(i) : 0;
    });
    for (std::size_t i = 0; i < N; ++i) cell_start_[cell_idx[i] + 1] += active_[i];
    int most = 0;  // the most grains in one cell: 27 of those bound a grain's candidates
    for (std::size_t c = 0; c < ncell; ++c)
        most = std::max(most, cell_start_[c + 1]), cell_start_[c + 1] += cell_start_[c];
    cell_items_.assign(static_cast<std::size_t>(cell_start_[ncell]), 0);
    {
        std::vector<int> fill(cell_start_.begin(), cell_start_.end() - 1);
        for (std::size_t i = 0; i < N; ++i)
            if (active_[i])
                cell_items_[static_cast<std::size_t>(fill[cell_idx[i]]++)] = static_cast<int>(i);
    }
    // Pass 1: candidates per grain; pass 2: fill, sorted by j, carrying the shear history of
    // contacts that existed before.
    // The rows are kept between builds: their capacity is reused, no allocation per build.
    auto& rows = rows_;
    rows.resize(N);
    on_spans([&](std::size_t, std::size_t b, std::size_t e) {
        // The arrays through local pointers (a row's push_back in the loop made the compiler load
        // the members' data pointers again for every candidate), and the pairs found go to a buffer
        // of indices with room for every candidate, written without a branch, sorted, then put in
        // the row.
        const double *px = x_.data(), *py = y_.data(), *pz = z_.data(), *pr = r_.data();
        std::vector<int> found(27 * static_cast<std::size_t>(most) + 1);
        const int *items = cell_items_.data(), *starts = cell_start_.data();
        const double skin = skin_;
        const int gnx = nx_, gny = ny_, gnz = nz_;
        for (std::size_t i = b; i < e; ++i) {
            rows[i].clear();
            if (!active_[i]) continue;
            auto& row = rows[i];
            std::size_t c = cell_idx[i];
            int cx = static_cast<int>(c % gnx), cy = static_cast<int>((c / gnx) % gny),
                cz = static_cast<int>(c / (static_cast<std::size_t>(gnx) * gny));
            const double xi = px[i], yi = py[i], zi = pz[i], ri = pr[i];
            const int ii = static_cast<int>(i);
            std::size_t n = 0;
            for (int dz = -1; dz <= 1; ++dz)
                for (int dy = -1; dy <= 1; ++dy)
                    for (int dx = -1; dx <= 1; ++dx) {
                        int X = cx + dx, Y = cy + dy, Z = cz + dz;
                        if (X < 0 || Y < 0 || Z < 0 || X >= gnx || Y >= gny || Z >= gnz) continue;
                        std::size_t cc = (static_cast<std::size_t>(Z) * gny + Y) * gnx + X;
                        // A cell's grains are in increasing index (filled so, above): each pair
                        // once, from its lower index, so only the cell's grains above i, taken from
                        // its end. (The row is sorted by j below: the order taken here does not
                        // matter.)
                        for (int k = starts[cc + 1] - 1; k >= starts[cc]; --k) {
                            const int j = items[k];
                            if (j <= ii) break;
                            const double ddx = xi - px[j], ddy = yi - py[j], ddz = zi - pz[j];
                            const double cut = ri + pr[j] + skin;
                            found[n] = j;
                            n += static_cast<std::size_t>(ddx * ddx + ddy * ddy + ddz * ddz <
                                                          cut * cut);
                        }
                    }
            std::sort(found.begin(), found.begin() + static_cast<std::ptrdiff_t>(n));
            row.resize(n);
            for (std::size_t m = 0; m < n; ++m) row[m].first = found[m];
            // Merge with the old row (sorted by j as well), through local pointers: the stores into
            // the row made the compiler load its size and the old list's data again at every slot.
            if (i + 1 < nb_start_.size()) {
                const int* old_j = nb_j_.data();
                const Vec3* old_xi = nb_xi_.data();
                auto* nw = row.data();
                std::size_t k = 0;
                for (std::size_t o = nb_start_[i], o1 = nb_start_[i + 1]; o < o1 && k < n; ++o) {
                    const int j = old_j[o];
                    while (k < n && nw[k].first < j) ++k;
                    if (k < n && nw[k].first == j) nw[k].second = old_xi[o];
                }
            }
        }
    });
    nb_start_.assign(N + 1, 0);
    for (std::size_t i = 0; i < N; ++i) nb_start_[i + 1] = nb_start_[i] + rows[i].size();
    const std::size_t pairs = nb_start_[N];
    nb_j_.resize(pairs);
    nb_xi_.resize(pairs);
    x0_.resize(N), y0_.resize(N), z0_.resize(N);
    on_spans([&](std::size_t, std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i) {
            std::size_t o = nb_start_[i];
            for (const auto& [j, xi] : rows[i]) {
                nb_j_[o] = j;
                nb_xi_[o] = xi;
                ++o;
            }
        }
        for (std::size_t i = b; i < e; ++i) x0_[i] = x_[i], y0_[i] = y_[i], z0_[i] = z_[i];
    });
}

// Renumbers the grains in the order of `key` (stable), so that a thread's range of indices is a
// compact region of the silo and its grains' neighbours are mostly its own: without it, grains
// mixed by the flow (and recycled ones) put every cache line in both cores' caches, and two
// threads ran slower than one. Contact histories follow their pairs into the new numbering.
void Silo::sort_grains(const std::vector<std::size_t>& key) {
    const std::size_t N = x_.size();
    std::vector<std::size_t> perm(N);  // new -> old
    for (std::size_t i = 0; i < N; ++i) perm[i] = i;
    std::stable_sort(perm.begin(), perm.end(),
                     [&](std::size_t a, std::size_t b) { return key[a] < key[b]; });
    std::vector<std::size_t> inv(N);  // old -> new
    for (std::size_t i = 0; i < N; ++i) inv[perm[i]] = i;
    auto apply = [&](auto& a) {
        auto old = a;
        for (std::size_t i = 0; i < N; ++i) a[i] = old[perm[i]];
    };
    for (auto* a : {&x_,  &y_,  &z_,  &vx_, &vy_, &vz_, &wx_,    &wy_,    &wz_, &fx_, &fy_,
                    &fz_, &tx_, &ty_, &tz_, &r_,  &m_,  &inv_m_, &inv_I_, &x0_, &y0_, &z0_})
        apply(*a);
    apply(active_);
    if (touching_.size() == N) apply(touching_);  // (only the threads' work estimate)
    {
        auto old = wall_xi_;
        for (std::size_t i = 0; i < N; ++i)
            for (int w = 0; w < 3; ++w) wall_xi_[3 * i + w] = old[3 * perm[i] + w];
    }
    // The pairs with a shear history, renumbered: kept under the lower new index; seen from the
    // other grain, the shear displacement is the opposite.
    if (nb_start_.size() != N + 1) return;
    std::vector<std::vector<std::pair<int, Vec3>>> rows(N);
    for (std::size_t a = 0; a < N; ++a)
        for (std::size_t k = nb_start_[a]; k < nb_start_[a + 1]; ++k) {
            const Vec3 xi = nb_xi_[k];
            if (xi.x == 0 && xi.y == 0 && xi.z == 0) continue;
            std::size_t A = inv[a], B = inv[static_cast<std::size_t>(nb_j_[k])];
            if (A < B)
                rows[A].push_back({static_cast<int>(B), xi});
            else
                rows[B].push_back({static_cast<int>(A), -xi});
        }
    nb_start_.assign(N + 1, 0);
    for (std::size_t i = 0; i < N; ++i) {
        std::sort(rows[i].begin(), rows[i].end(),
                  [](const auto& p, const auto& q) { return p.first < q.first; });
        nb_start_[i + 1] = nb_start_[i] + rows[i].size();
    }
    nb_j_.resize(nb_start_[N]);
    nb_xi_.resize(nb_start_[N]);
    for (std::size_t i = 0; i < N; ++i) {
        std::size_t o = nb_start_[i];
        for (const auto& [j, xi] : rows[i]) nb_j_[o] = j, nb_xi_[o++] = xi;
    }
}

// ---- forces --------------------------------------------------------------------------------

void Silo::PairBatch::reserve(std::size_t pairs) {
    const std::size_t need = n + pairs + lanes;
    if (i.size() >= need) return;
    const std::size_t cap = std::max(need, 2 * i.size());
    i.resize(cap), k.resize(cap);
    for (auto* a : {&fx, &fy, &fz, &cx, &cy, &cz, &rx, &ry, &rz, &sx, &sy, &sz}) a->resize(cap);
}

void Silo::PairBatch::pad() {
    if (n == 0) return;
    for (std::size_t q = n; q % lanes != 0; ++q) i[q] = i[n - 1], k[q] = k[n - 1];
}

// The pairs of a batch (each i < j = nb_j_[k], touching): the force on i, n x F_t and the rolling
// torque on i, and the new shear displacement, which is then stored for the real pairs. n points
// from j to i; the relative velocity at the contact point is v_i - v_j - (r_i w_i + r_j w_j) x n.
// Grain j receives the opposite force, the torque -r_j n x F_t from it, and the opposite rolling
// torque (the CDT torque is odd in w_i - w_j and even in n).
//
// One loop without branches over the batch (padded to a multiple of `lanes`), so the compiler
// computes several pairs at a time in vector registers (each lane is the same arithmetic as
// contact.hpp's functions on one pair); one compiled copy serves the serial pass and the threads.
SILOFLUX_HOT void Silo::pair_kernel(PairBatch& b, const int* J_, Vec3* XI_) {
    constexpr std::size_t L = PairBatch::lanes;
    const std::size_t padded = (b.n + L - 1) / L * L;
    const double* __restrict X = x_.data();
    const double* __restrict Y = y_.data();
    const double* __restrict Z = z_.data();
    const double* __restrict VX = vx_.data();
    const double* __restrict VY = vy_.data();
    const double* __restrict VZ = vz_.data();
    const double* __restrict WX = wx_.data();
    const double* __restrict WY = wy_.data();
    const double* __restrict WZ = wz_.data();
    const double* __restrict R = r_.data();
    const double* __restrict M = m_.data();
    const int* __restrict J = J_;
    const Vec3* __restrict XI = XI_;
    const int* __restrict BI = b.i.data();
    const int* __restrict BK = b.k.data();
    double* __restrict fx = b.fx.data();
    double* __restrict fy = b.fy.data();
    double* __restrict fz = b.fz.data();
    double* __restrict cx = b.cx.data();
    double* __restrict cy = b.cy.data();
    double* __restrict cz = b.cz.data();
    double* __restrict rx = b.rx.data();
    double* __restrict ry = b.ry.data();
    double* __restrict rz = b.rz.data();
    double* __restrict sx = b.sx.data();
    double* __restrict sy = b.sy.data();
    double* __restrict sz = b.sz.data();
    const PairProps props = props_;
    const double dt = dt_, mu_s = cfg_.material.mu_s, mu_r = cfg_.material.mu_r;
    SILOFLUX_IVDEP
    for (std::size_t q = 0; q < padded; ++q) {
        {
            const int i = BI[q], k = BK[q], j = J[k];
            const Vec3 d{X[i] - X[j], Y[i] - Y[j], Z[i] - Z[j]};
            const double ri = R[i], rj = R[j], rsum = ri + rj;
            const double dist = std::sqrt(dot(d, d));
            const Vec3 n = (1.0 / dist) * d;
            const double dn = rsum - dist;
            const Vec3 wi{WX[i], WY[i], WZ[i]}, wj{WX[j], WY[j], WZ[j]};
            const Vec3 wsum = ri * wi + rj * wj;
            const Vec3 vrel =
                (Vec3{VX[i], VY[i], VZ[i]} - Vec3{VX[j], VY[j], VZ[j]}) - cross(wsum, n);
            const double vn = dot(vrel, n);
            const Vec3 vt = vrel - vn * n;
            const double mi = M[i], mj = M[j];
            const double Rstar = ri * rj / rsum, mstar = mi * mj / (mi + mj);
            const NormalContact nc = hertz_normal(dn, vn, Rstar, mstar, props);
            Vec3 xi{XI[k].x, XI[k].y, XI[k].z};
            const Vec3 Ft = tangential_history(xi, vt, n, dt, nc, mu_s);
            const Vec3 f = nc.Fn * n + Ft, c = cross(n, Ft);
            const Vec3 roll = cdt_rolling_torque(wi - wj, n, mu_r, nc.Fn_elastic, Rstar);
            fx[q] = f.x, fy[q] = f.y, fz[q] = f.z;
            cx[q] = c.x, cy[q] = c.y, cz[q] = c.z;
            rx[q] = roll.x, ry[q] = roll.y, rz[q] = roll.z;
            sx[q] = xi.x, sy[q] = xi.y, sz[q] = xi.z;
        }
    }
    for (std::size_t q = 0; q < b.n; ++q)
        XI_[static_cast<std::size_t>(BK[q])] = {sx[q], sy[q], sz[q]};
}

// Which of the listed pairs in slots [K0, K1) touch, into batch.touch (0 or 1, indexed from K0;
// the lower grain of each slot in batch.own, the upper in `upper`); the others lose their shear
// history. One loop
// without branches over a block's slots, which GCC vectorizes. A removed grain needs no check
// here: it was moved to `removed_z`, far from every grain in the silo (handle_outflow); the
// pairs of two removed grains are dropped by the caller.
SILOFLUX_HOT void Silo::scan_block(std::size_t K0, std::size_t K1, const int* upper,
                                   PairBatch& batch) {
    if (K1 == K0) return;  // (no slots: the arrays may be empty)
    const double* __restrict X = x_.data();
    const double* __restrict Y = y_.data();
    const double* __restrict Z = z_.data();
    const double* __restrict R = r_.data();
    const int* __restrict J = upper;
    const int* __restrict I = batch.own.data();
    int* __restrict T = batch.touch.data();
    Vec3* __restrict XI = nb_xi_.data() + K0;
    const std::size_t S = K1 - K0;
    SILOFLUX_IVDEP
    for (std::size_t m = 0; m < S; ++m) {
        const int i = I[m], j = J[m];
        const double dx = X[i] - X[j], dy = Y[i] - Y[j], dz = Z[i] - Z[j];
        const double rsum = R[i] + R[j];
        const bool t = dx * dx + dy * dy + dz * dz < rsum * rsum;
        T[m] = t ? 1 : 0;
        const double keep = t ? 1.0 : 0.0;
        XI[m].x *= keep, XI[m].y *= keep, XI[m].z *= keep;
    }
}

// The walls' forces and torques on grain i, added to F and T: the base plane over its solid part
// (everywhere while plugged), the hole's rim edge, the cylinder. A wall is at rest; R* = r_i,
// m* = m_i.
[[gnu::always_inline]] inline void Silo::wall_contacts(std::size_t i, const GrainState& gi, Vec3& F,
                                                       Vec3& T) {
    const double ri = gi.r, mi = gi.m;
    const double mu_s = cfg_.material.mu_s, mu_r = cfg_.material.mu_r;
    auto wall = [&](Vec3 n, double dn, Vec3& hist) {
        const Vec3 vrel = gi.v - cross(ri * gi.w, n);
        const double vn = dot(vrel, n);
        const Vec3 vt = vrel - vn * n;
        const NormalContact nc = hertz_normal(dn, vn, ri, mi, props_);
        const Vec3 Ft = tangential_history(hist, vt, n, dt_, nc, mu_s);
        F = F + nc.Fn * n + Ft;
        T = T - ri * cross(n, Ft);
        T = T + cdt_rolling_torque(gi.w, n, mu_r, nc.Fn_elastic, ri);
    };
    const Vec3 xi = gi.x;
    Vec3* hist = &wall_xi_[3 * i];
    const double rho2 = xi.x * xi.x + xi.y * xi.y, rho = std::sqrt(rho2);
    bool plane = false, rim = false;
    if (!open_ || rho >= R_hole_) {
        if (xi.z >= 0 && xi.z < ri) {
            wall({0, 0, 1}, ri - xi.z, hist[0]);
            plane = true;
        } else if (xi.z < 0 && xi.z > -ri) {
            wall({0, 0, -1}, ri + xi.z, hist[0]);
            plane = true;
        }
    } else if (rho > 0) {
        // Over the hole: the rim edge, the circle of radius R_hole in the plane z = 0.
        const Vec3 p{R_hole_ * xi.x / rho, R_hole_ * xi.y / rho, 0};
        const Vec3 d = xi - p;
        const double dist = norm(d);
        if (dist < ri && dist > 0) {
            wall((1.0 / dist) * d, ri - dist, hist[1]);
            rim = true;
        }
    }
    if (!plane) hist[0] = {};
    if (!rim) hist[1] = {};
    const double dc = rho + ri - R_cyl_;
    if (dc > 0 && rho > 0) {
        wall({-xi.x / rho, -xi.y / rho, 0}, dc, hist[2]);
    } else {
        hist[2] = {};
    }
}

// Stores grain i's force and torque and, with kick_h > 0, gives it the step's second half kick
// (while the grain is in cache).
[[gnu::always_inline]] inline void Silo::finish_grain(std::size_t i, Vec3 F, Vec3 T,
                                                      double kick_h) {
    fx_[i] = F.x, fy_[i] = F.y, fz_[i] = F.z;
    tx_[i] = T.x, ty_[i] = T.y, tz_[i] = T.z;
    if (kick_h > 0) {
        vx_[i] += kick_h * F.x * inv_m_[i], vy_[i] += kick_h * F.y * inv_m_[i],
            vz_[i] += kick_h * F.z * inv_m_[i];
        wx_[i] += kick_h * T.x * inv_I_[i], wy_[i] += kick_h * T.y * inv_I_[i],
            wz_[i] += kick_h * T.z * inv_I_[i];
    }
}

// Forces on every grain: each pair computed once and its result given to both grains (Newton's
// third law). Every grain's sum is taken in one order: gravity, then the pairs it is the upper
// index of (in increasing lower index), then its own pairs (in increasing j), then the walls; so
// one thread and several give identical results (tested).
//
// On several threads each takes a contiguous range of grains with an equal share of the estimated
// work (not an equal number of grains: those falling onto the column have few pairs). The pairs
// whose upper grain lies in a later thread's range ("crossing") are computed by that later thread
// first, into slots; then it does its range as one thread would. The earlier thread needs those
// slots only when its sums reach the first grain with a crossing pair (near the end of its range,
// the grains nearest the cut), and waits there for a flag, not at a barrier for the whole team:
// by then the slots are normally long ready. So each crossing pair's data go between the cores
// once each way a step, and the earlier thread's lines of a crossing pair are read by the other
// thread only before the flag, the kick that writes them comes after it.
SILOFLUX_HOT void Silo::compute_forces(double kick_h) {
    const std::size_t N = x_.size();
    const int nt = team();
    if (nt < 2) {
        sync_cross_history();
        if (batches_.empty()) batches_.resize(1);
        force_range(0, N, 0, kick_h, batches_[0], 0, 0);
        forces_valid_ = true;
        return;
    }
    if (!plan_holds(nt)) plan_ranges(nt);
    if (batches_.size() < static_cast<std::size_t>(nt))
        batches_.resize(static_cast<std::size_t>(nt));
    if (ready_.size() != static_cast<std::size_t>(nt) * ready_stride)
        ready_.assign(static_cast<std::size_t>(nt) * ready_stride, 0);
    ++force_gen_;
#pragma omp parallel num_threads(nt)
    {
        int tid = 0;
#ifdef _OPENMP
        tid = omp_get_thread_num();
#endif
        range_time_[static_cast<std::size_t>(tid) * ready_stride] +=
            force_share(tid, force_gen_, kick_h);
    }  // omp parallel
    forces_valid_ = true;
}

// Thread tid's part of the threaded force pass numbered gen: its crossing pairs, its flag, its
// range. Returns the time it took, less the time it waited for the later threads' slots.
double Silo::force_share(int tid, long gen, double kick_h) {
    const auto t = static_cast<std::size_t>(tid);
    PairBatch& batch = batches_[t];
    const auto t0 = std::chrono::steady_clock::now();
    crossing_pairs(tid, batch);
    ready_[t * ready_stride + 1] = static_cast<long>(batch.n);
    std::atomic_ref<long>(ready_[t * ready_stride]).store(gen, std::memory_order_release);
    const double waited =
        force_range(range_start_[t], range_start_[t + 1], cross_begin_[t], kick_h, batch, tid, gen);
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() - waited;
}

// Thread tid's crossing pairs: those whose upper grain is in its range, in increasing lower grain
// (so the other range's lines are read in order). The touch test is scan_block's (and a removed
// grain's pairs are dropped); the pairs go through the same kernel as all others, so their results
// do not depend on which thread computes them.
void Silo::crossing_pairs(int tid, PairBatch& batch) {
    const auto t = static_cast<std::size_t>(tid);
    batch.n = 0;
    if (t == 0) return;  // (no earlier range)
    // Results go to this thread's part of cross_res_, from m0, one per touching pair; a pair that
    // does not touch points at the zero result at the end.
    const std::size_t m0 = cross_own_start_[t], m1 = cross_own_start_[t + 1], zero = cross_.size();
    batch.reserve(m1 - m0);
    for (std::size_t m = m0; m < m1; ++m) {
        const std::size_t q = cross_own_[m];
        const std::size_t i = cross_[q].first, j = static_cast<std::size_t>(cross_j_[q]);
        const double dx = x_[i] - x_[j], dy = y_[i] - y_[j], dz = z_[i] - z_[j],
                     rsum = r_[i] + r_[j];
        // (a grain removed since the last build still has its row: its pairs are dropped)
        const int touch =
            static_cast<int>(dx * dx + dy * dy + dz * dz < rsum * rsum) & active_[i] & active_[j];
        if (active_[i]) cross_xi_[q] = static_cast<double>(touch) * cross_xi_[q];
        cross_at_[q] = static_cast<std::uint32_t>(touch ? m0 + batch.n : zero);
        batch.i[batch.n] = static_cast<int>(i);
        batch.k[batch.n] = static_cast<int>(q);
        batch.n += static_cast<std::size_t>(touch);
    }
    batch.pad();
    pair_kernel(batch, cross_j_.data(), cross_xi_.data());
    for (std::size_t p = 0; p < batch.n; ++p)
        cross_res_[m0 + p] = {{batch.fx[p], batch.fy[p], batch.fz[p]},
                              {batch.cx[p], batch.cy[p], batch.cz[p]},
                              {batch.rx[p], batch.ry[p], batch.rz[p]}};
}

// Whether every later thread has published this step's crossing slots (no wait).
bool Silo::crossing_ready(int tid, long gen) const {
    const std::size_t nts = ready_.size() / ready_stride;
    for (std::size_t u = static_cast<std::size_t>(tid) + 1; u < nts; ++u)
        if (std::atomic_ref<const long>(ready_[u * ready_stride]).load(std::memory_order_acquire) <
            gen)
            return false;
    return true;
}

// Waits until every later thread has published this step's crossing slots; returns the time it
// waited (0 if they were ready). Spins, then yields, so that an overloaded machine (more threads
// than cores) still lets the other thread run.
double Silo::wait_crossing(int tid, long gen) const {
    if (crossing_ready(tid, gen)) return 0;
    const auto w0 = std::chrono::steady_clock::now();
    for (long spins = 0; !crossing_ready(tid, gen); ++spins) {
        if (spins < 20000) {
#if defined(__x86_64__) || defined(__i386__)
            __builtin_ia32_pause();
#endif
        } else {
            std::this_thread::yield();
        }
    }
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
}

// Whether the threads' plan made by plan_ranges still holds for a pass on nt threads: made at the
// last neighbour build, for nt threads and these grains, and with the crossing pairs' histories
// still in cross_xi_. A pass on one thread (the team can shrink and grow between two calls) takes
// them back into nb_xi_ and goes on there: cross_xi_ is stale from then on, and a new plan takes
// them from nb_xi_ again.
bool Silo::plan_holds(int nt) const {
    const auto nts = static_cast<std::size_t>(nt);
    return plan_build_ == builds_ && range_start_.size() == nts + 1 &&
           range_start_.back() == x_.size() && cross_xi_live_;
}

// While the threads' plan holds the crossing pairs' histories (cross_xi_), those in nb_xi_ are
// stale: this puts them back, before anything else reads nb_xi_ (a build, a sort, one thread).
void Silo::sync_cross_history() {
    if (!cross_xi_live_) return;
    for (std::size_t q = 0; q < cross_.size(); ++q) nb_xi_[cross_[q].second] = cross_xi_[q];
    cross_xi_live_ = false;
}

// The threads' ranges of grains, kept until the next neighbour build: thread t starts at the first
// grain whose work before it reaches t/nt of the total. A grain's work is estimated from the last
// step: a touching pair costs about as much as ten pairs that only share the list, and a grain
// (its walls and kick) about four. Then the list of the pairs that cross into a later range.
// The ranges decide only who computes what, never the order of a sum: the result is the same.
void Silo::plan_ranges(int nt) {
    const std::size_t N = x_.size();
    sync_cross_history();  // (the old plan's crossing pairs)
    if (touching_.size() != N) touching_.assign(N, 0);
    std::vector<double> work(N + 1, 0.0);  // its prefix sum
    auto estimate = [&](std::size_t i) {
        return active_[i]
                   ? 4.0 + static_cast<double>(nb_start_[i + 1] - nb_start_[i]) + 9.0 * touching_[i]
                   : 0.0;
    };
    // The estimate misses costs (cache misses, sliding contacts, walls) that differ between parts
    // of the silo; so each thread's time since the last plan corrects it over that thread's old
    // range: a range that took longer than its estimate said weighs more (by at most 2x).
    std::vector<double> scale(N, 1.0);
    const auto nts = static_cast<std::size_t>(nt);
    if (range_time_.size() == nts * ready_stride && range_start_.size() == nts + 1 &&
        range_start_[nts] == N) {
        std::vector<double> rate(nts, 0.0);
        double sum = 0;
        for (std::size_t t = 0; t < nts; ++t) {
            double w = 0;
            for (std::size_t i = range_start_[t]; i < range_start_[t + 1]; ++i) w += estimate(i);
            const double time = range_time_[t * ready_stride];
            rate[t] = w > 0 && time > 0 ? time / w : 0.0;
            sum += rate[t];
        }
        const bool all = std::all_of(rate.begin(), rate.end(), [](double r) { return r > 0; });
        if (all && sum > 0)
            for (std::size_t t = 0; t < nts; ++t)
                for (std::size_t i = range_start_[t]; i < range_start_[t + 1]; ++i)
                    scale[i] = std::clamp(rate[t] * static_cast<double>(nts) / sum, 0.5, 2.0);
    }
    range_time_.assign(nts * ready_stride, 0.0);
    for (std::size_t i = 0; i < N; ++i) work[i + 1] = work[i] + scale[i] * estimate(i);
    range_start_.assign(static_cast<std::size_t>(nt) + 1, N);
    range_start_[0] = 0;
    for (int t = 1; t < nt; ++t) {
        const double target = work[N] * t / nt;
        range_start_[static_cast<std::size_t>(t)] = static_cast<std::size_t>(
            std::lower_bound(work.begin(), work.end(), target) - work.begin());
    }
    // The crossing pairs in increasing i (so each range's, and each grain's, are consecutive),
    // their slots, and the transpose: for each upper grain j, its crossing pairs in increasing i.
    cross_.clear();
    cross_begin_.assign(static_cast<std::size_t>(nt) + 1, 0);
    for (std::size_t t = 0; t + 1 < range_start_.size(); ++t) {
        cross_begin_[t] = cross_.size();
        const std::size_t e = range_start_[t + 1];
        if (e == N) continue;
        for (std::size_t i = range_start_[t]; i < e; ++i)
            for (std::size_t k = split_at(i, e); k < nb_start_[i + 1]; ++k)
                cross_.emplace_back(i, k);
    }
    cross_begin_[static_cast<std::size_t>(nt)] = cross_.size();
    const std::size_t C = cross_.size();
    crossing_slots_ += C;
    planned_slots_ += nb_start_[N];
    cross_res_.assign(C + 1, CrossResult{});  // (the last: the zero result)
    cross_at_.assign(C, static_cast<std::uint32_t>(C));
    cross_in_start_.assign(N + 1, 0);
    for (const auto& ik : cross_) ++cross_in_start_[static_cast<std::size_t>(nb_j_[ik.second]) + 1];
    for (std::size_t j = 0; j < N; ++j) cross_in_start_[j + 1] += cross_in_start_[j];
    cross_in_.resize(C);
    std::vector<std::size_t> at(cross_in_start_.begin(), cross_in_start_.end() - 1);
    for (std::size_t q = 0; q < C; ++q)
        cross_in_[at[static_cast<std::size_t>(nb_j_[cross_[q].second])]++] = q;
    cross_j_.resize(C);
    cross_xi_.resize(C);
    for (std::size_t q = 0; q < C; ++q)
        cross_j_[q] = nb_j_[cross_[q].second], cross_xi_[q] = nb_xi_[cross_[q].second];
    cross_xi_live_ = true;
    // Each thread's share of them (those into its range), in increasing lower grain: the lines of
    // the earlier range are then read in order, which the hardware prefetches.
    auto owner = [&](std::size_t q) {
        const auto j = static_cast<std::size_t>(cross_j_[q]);
        return static_cast<std::size_t>(
                   std::upper_bound(range_start_.begin(), range_start_.end(), j) -
                   range_start_.begin()) -
               1;
    };
    cross_own_start_.assign(nts + 1, 0);
    for (std::size_t q = 0; q < C; ++q) ++cross_own_start_[owner(q) + 1];
    for (std::size_t t = 0; t < nts; ++t) cross_own_start_[t + 1] += cross_own_start_[t];
    cross_own_.resize(C);
    std::vector<std::size_t> fill(cross_own_start_.begin(), cross_own_start_.end() - 1);
    for (std::size_t q = 0; q < C; ++q) cross_own_[fill[owner(q)]++] = q;
    plan_build_ = builds_;
}

// The first of grain i's slots whose upper grain is at or beyond `e` (the row is sorted by j).
[[gnu::always_inline]] inline std::size_t Silo::split_at(std::size_t i, std::size_t e) const {
    std::size_t k = nb_start_[i + 1];
    while (k > nb_start_[i] && static_cast<std::size_t>(nb_j_[k - 1]) >= e) --k;
    return k;
}

// Grains [b, e): their forces and torques, and the second half kick. The pairs reaching into this
// range from an earlier one are in the slots already (this thread computed them); those reaching
// into a later range are once that range's thread raises its flag, which the first grain that
// needs one waits for (thread tid). Until then the other thread may be reading those grains, and
// none of them is kicked before it.
// Grain j > i receives its share while i is done, so by the time the loop reaches j it holds
// gravity and its lower pairs in increasing i; no grain below i is read again here, so i can be
// kicked at once.
//
// The grains go in blocks of about `block_pairs` touching pairs: first the block's pairs are
// found and computed (pair_kernel), then each grain of the block, in order, sums them and hands
// j its share, as above. The pairs of a block read only grains of index at or above the block's
// first, none of them kicked yet, so computing them ahead changes nothing.
SILOFLUX_HOT double Silo::force_range(std::size_t b, std::size_t e, std::size_t cross_slot,
                                      double kick_h, PairBatch& batch, int tid, long gen) {
    constexpr std::size_t block_slots = 512;  // listed pairs per block: about 230 touching
    const double g = cfg_.g;
    const std::size_t N = x_.size();
    for (std::size_t i = b; i < e; ++i) {
        fx_[i] = 0, fy_[i] = 0, fz_[i] = -m_[i] * g;
        tx_[i] = ty_[i] = tz_[i] = 0;
    }
    // From earlier ranges: the crossing pairs (i < b, j), in increasing i.
    if (b > 0) {
        for (std::size_t j = b; j < e; ++j) {
            if (!active_[j]) continue;
            const double rj = r_[j];
            for (std::size_t q = cross_in_start_[j]; q < cross_in_start_[j + 1]; ++q) {
                const CrossResult& res = cross_res_[cross_at_[cross_in_[q]]];
                const Vec3 f = res.f, tc = res.c, roll = res.roll;
                fx_[j] = fx_[j] - f.x, fy_[j] = fy_[j] - f.y, fz_[j] = fz_[j] - f.z;
                tx_[j] = (tx_[j] - rj * tc.x) - roll.x;
                ty_[j] = (ty_[j] - rj * tc.y) - roll.y;
                tz_[j] = (tz_[j] - rj * tc.z) - roll.z;
            }
        }
    }
    const bool count = touching_.size() == N;
    bool slots_ready = e == N;
    double waited = 0;
    // Once the later threads' flags are up, the lines this range will read from their caches (the
    // packed results) and those of its crossing grains, which it will write (the kick, then the
    // drift) and which the other core read, are asked for ahead: 40 a block, so that their way
    // between the cores overlaps the blocks before the crossing grains. Alternated in one
    // invocation against the same pass without it (default deck, 245-353 ns): 1.03x (median of 8).
    const auto tt = static_cast<std::size_t>(tid);
    bool flags_seen = e == N || cross_begin_[tt] == cross_begin_[tt + 1];  // (nothing to ask for)
    LinePrefetcher ahead;
    for (std::size_t i0 = b; i0 < e;) {
        if (!flags_seen && (flags_seen = crossing_ready(tid, gen))) {
            const std::size_t nts = ready_.size() / ready_stride;
            for (std::size_t u = tt + 1; u < nts; ++u)
                ahead.add(
                    cross_res_.data() + cross_own_start_[u],
                    static_cast<std::size_t>(ready_[u * ready_stride + 1]) * sizeof(CrossResult),
                    false);
            const std::size_t f = cross_[cross_begin_[tt]].first;
            for (const std::vector<double>* a : {&vx_, &vy_, &vz_, &wx_, &wy_, &wz_, &x_, &y_, &z_})
                ahead.add(a->data() + f, (e - f) * sizeof(double), true);
        }
        ahead.issue(40);
        // The block: grains [i0, i1), their listed pairs the slots [K0, K1).
        std::size_t i1 = i0;
        const std::size_t K0 = nb_start_[i0];
        while (i1 < e && nb_start_[i1] - K0 < block_slots) ++i1;
        const std::size_t K1 = nb_start_[i1], S = K1 - K0;
        batch.n = 0;
        batch.reserve(S);
        if (batch.own.size() < S)
            batch.own.resize(2 * S), batch.touch.resize(2 * S), batch.upper.resize(2 * S);
        batch.grain_split.clear();
        for (std::size_t i = i0; i < i1; ++i) {
            std::fill(batch.own.begin() + static_cast<std::ptrdiff_t>(nb_start_[i] - K0),
                      batch.own.begin() + static_cast<std::ptrdiff_t>(nb_start_[i + 1] - K0),
                      static_cast<int>(i));
            batch.grain_split.push_back(e == N ? nb_start_[i + 1] : split_at(i, e));
        }
        // The slots reaching into a later range are scanned with the grain itself in place of
        // the upper grain: that thread computes those pairs (their histories are in cross_xi_),
        // and reading the other range's positions here would only put its lines in this core's
        // cache, to be taken back when that thread's drift writes them.
        const int* upper = nb_j_.data() + K0;
        bool crossing = false;  // (only the blocks at the end of an earlier range have such slots)
        if (e != N)
            for (std::size_t i = i0; i < i1; ++i)
                crossing |= batch.grain_split[i - i0] < nb_start_[i + 1];
        if (crossing) {
            std::copy(nb_j_.begin() + static_cast<std::ptrdiff_t>(K0),
                      nb_j_.begin() + static_cast<std::ptrdiff_t>(K1), batch.upper.begin());
            for (std::size_t i = i0; i < i1; ++i)
                for (std::size_t k = batch.grain_split[i - i0]; k < nb_start_[i + 1]; ++k)
                    batch.upper[k - K0] = static_cast<int>(i);
            upper = batch.upper.data();
        }
        scan_block(K0, K1, upper, batch);
        // Its touching pairs, in order (not those reaching into a later range).
        batch.grain_end.clear();
        for (std::size_t i = i0; i < i1; ++i) {
            const std::size_t k0 = nb_start_[i], ks = batch.grain_split[i - i0];
            const std::size_t n0 = batch.n;
            // (A removed grain's pairs are never taken: two grains removed side by side sit at the
            // same z and may still seem to touch.)
            if (active_[i])
                for (std::size_t k = k0; k < ks; ++k) {
                    batch.k[batch.n] = static_cast<int>(k);
                    batch.i[batch.n] = static_cast<int>(i);
                    batch.n += batch.touch[k - K0];
                }
            if (count) touching_[i] = static_cast<std::uint32_t>(batch.n - n0);
            batch.grain_end.push_back(batch.n);
        }
        batch.pad();
        pair_kernel(batch, nb_j_.data(), nb_xi_.data());
        // Each grain in order: its pairs, its share to each j, its outgoing crossing pairs, walls,
        // kick.
        std::size_t p = 0;
        for (std::size_t i = i0; i < i1; ++i) {
            const std::size_t ks = batch.grain_split[i - i0], k1 = nb_start_[i + 1];
            const std::size_t slot0 = cross_slot;
            cross_slot += k1 - ks;
            if (!active_[i]) continue;
            const GrainState gi = grain(i);
            Vec3 F{fx_[i], fy_[i], fz_[i]}, T{tx_[i], ty_[i], tz_[i]};
            for (const std::size_t pe = batch.grain_end[i - i0]; p < pe; ++p) {
                const Vec3 f{batch.fx[p], batch.fy[p], batch.fz[p]},
                    c{batch.cx[p], batch.cy[p], batch.cz[p]};
                const Vec3 roll{batch.rx[p], batch.ry[p], batch.rz[p]};
                F = F + f;
                T = T - gi.r * c + roll;
                const auto j =
                    static_cast<std::size_t>(nb_j_[static_cast<std::size_t>(batch.k[p])]);
                const double rj = r_[j];
                fx_[j] = fx_[j] - f.x, fy_[j] = fy_[j] - f.y, fz_[j] = fz_[j] - f.z;
                tx_[j] = (tx_[j] - rj * c.x) - roll.x;
                ty_[j] = (ty_[j] - rj * c.y) - roll.y;
                tz_[j] = (tz_[j] - rj * c.z) - roll.z;
            }
            if (k1 > ks &&
                !slots_ready) {  // the first pair into a later range: its slot from that thread
                waited = wait_crossing(tid, gen);
                slots_ready = true;
            }
            for (std::size_t q = slot0; q < slot0 + (k1 - ks); ++q) {  // into later ranges
                const CrossResult& res = cross_res_[cross_at_[q]];
                F = F + res.f;
                T = T - gi.r * res.c + res.roll;
            }
            wall_contacts(i, gi, F, T);
            finish_grain(i, F, T, kick_h);
        }
        i0 = i1;
    }
    return waited;
}

// ---- time stepping -------------------------------------------------------------------------

// The first half kick and the drift of grains [b, e), counting the active grains, those below the
// exit (for the serial outflow pass, run only when one left) and those that moved more than half
// the skin since the last build (a grain below the exit is not counted there: it is recycled or
// removed next, never a reason to build).
// On several threads each takes the grains of its range in the force pass, whose lines are in its
// cache already: with an even split by index, the grains between the two boundaries went from one
// core's cache to the other's twice a step.
// The loop has no branch, so GCC vectorizes it: an inactive grain gets a zero kick and drift,
// an active one the same arithmetic as with the branch (h and dt times one).
SILOFLUX_HOT Silo::DriftCounts Silo::drift(std::size_t b, std::size_t e, double h) {
    const double lim2 = 0.25 * skin_ * skin_, dt = dt_, z_out = z_out_;
    long active = 0, below = 0, far = 0;
    SILOFLUX_IVDEP
    for (std::size_t i = b; i < e; ++i) {
        const int a = active_[i];
        const double ha = a ? h : 0.0, dta = a ? dt : 0.0;
        vx_[i] += ha * fx_[i] * inv_m_[i], vy_[i] += ha * fy_[i] * inv_m_[i],
            vz_[i] += ha * fz_[i] * inv_m_[i];
        wx_[i] += ha * tx_[i] * inv_I_[i], wy_[i] += ha * ty_[i] * inv_I_[i],
            wz_[i] += ha * tz_[i] * inv_I_[i];
        x_[i] += dta * vx_[i], y_[i] += dta * vy_[i], z_[i] += dta * vz_[i];
        const double dx = x_[i] - x0_[i], dy = y_[i] - y0_[i], dz = z_[i] - z0_[i];
        const int in = z_[i] >= z_out;
        active += a;
        below += a & (1 - in);
        far += a & in & (dx * dx + dy * dy + dz * dz > lim2);
    }
    return {active, below, far};
}

SILOFLUX_HOT void Silo::step() {
    const std::size_t N = x_.size();
    if (rebuild_ || nb_start_.size() != N + 1) build_neighbours();
    if (!forces_valid_) compute_forces();
    const auto nts = static_cast<std::size_t>(team());
    if (drift_counts_.size() < 2 * nts) drift_counts_.resize(2 * nts);
    on_spans([&](std::size_t t, std::size_t b, std::size_t e) {
        drift_counts_[t] = drift(b, e, 0.5 * dt_);
    });
    DriftCounts sum;
    for (std::size_t t = 0; t < nts; ++t) sum += drift_counts_[t];
    finish_step(sum);
}

// The rest of a step after its drift: the outflow, a neighbour build if one is due, the force
// pass with the second half kick.
void Silo::finish_step(const DriftCounts& c) {
    if (c.below) handle_outflow();
    if (rebuild_ || c.far > 0) build_neighbours();
    compute_forces(0.5 * dt_);
    t_ += dt_;
    ++steps_;
    particle_steps_ += c.active;
}

// Up to n steps on the threads' team in one parallel region, until a step needs the serial work
// between its drift and its force pass (a grain below the exit, a neighbour build): that step is
// finished outside the region. Returns the steps done. Between two steps of the region the threads
// meet once, at a barrier after the drift (the later thread's crossing pairs read the earlier
// thread's drifted grains); a region per pass met four times (two forks, two joins), each a few
// cache lines between the cores. Nothing else changes: the passes are those of step(), on the same
// ranges, so the results are the same.
long Silo::team_steps(long n) {
    const std::size_t N = x_.size();
    const int nt = team();
    const auto nts = static_cast<std::size_t>(nt);
    const bool ready = nt > 1 && !rebuild_ && nb_start_.size() == N + 1 && forces_valid_ &&
                       plan_holds(nt) && batches_.size() >= nts &&
                       ready_.size() == nts * ready_stride &&
                       range_time_.size() == nts * ready_stride;
    if (!ready) {
        step();
        return 1;
    }
    const double h = 0.5 * dt_;
    const long gen0 = force_gen_;
    // Each thread's counts of the drift, two sets (by the step's parity): a thread may be in the
    // next step's drift while another still reads this step's sums.
    if (drift_counts_.size() < 2 * nts) drift_counts_.resize(2 * nts);
    long done = 0, active = 0;
    bool tail = false;
    DriftCounts last;
    on_spans([&](std::size_t t, std::size_t b, std::size_t e) {  // (the ranges: planned for nt)
        double busy = 0;
        for (long k = 0; k < n; ++k) {
            const DriftCounts c = drift(b, e, h);
            const std::size_t set = static_cast<std::size_t>(k & 1) * nts;
            drift_counts_[set + t] = c;
#pragma omp barrier
            DriftCounts sum;
            for (std::size_t u = set; u < set + nts; ++u) sum += drift_counts_[u];
            if (sum.below > 0 ||
                sum.far > 0) {  // (every thread sees the same sums: all leave here)
                if (t == 0) tail = true, last = sum, done = k;
                break;
            }
            busy += force_share(static_cast<int>(t), gen0 + k + 1, h);
            if (t == 0) done = k + 1, active += sum.active;
        }
        range_time_[t * ready_stride] += busy;
    });
    force_gen_ = gen0 + done;
    for (long k = 0; k < done; ++k) t_ += dt_;  // (as step() adds it: the same t_)
    steps_ += done;
    region_steps_ += done;
    particle_steps_ += active;
    if (!tail) return done;
    finish_step(last);
    return done + 1;
}

void Silo::advance(long n) {
    while (n > 0) n -= team() > 1 ? team_steps(n) : (step(), 1);
}

void Silo::run(double seconds) { advance(static_cast<long>(std::llround(seconds / dt_))); }

void Silo::handle_outflow() {
    // No neighbour rebuild for a grain that leaves. A removed grain's contacts are skipped by the
    // active check. A recycled one keeps its old row (grains far below: the distance check keeps
    // those contacts off and clears their histories) and has none of its new neighbours yet; it
    // is placed at least a skin away from every grain and its reference position is reset, so the
    // skin criterion (no grain moves more than half a skin between builds) still guarantees a
    // rebuild before it can touch anything.
    for (std::size_t i = 0; i < x_.size(); ++i) {
        if (!active_[i] || z_[i] >= z_out_) continue;
        mass_out_ += m_[i];
        ++grains_out_;
        wall_xi_[3 * i] = wall_xi_[3 * i + 1] = wall_xi_[3 * i + 2] = {};
        if (cfg_.recycle && place_on_top(i)) {
            x0_[i] = x_[i], y0_[i] = y_[i], z0_[i] = z_[i];
        } else {
            active_[i] = 0;
            z_[i] = removed_z;  // far below everything: no distance check can find it (scan_block)
        }
    }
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
        vx_[i] = vy_[i] = 0, vz_[i] = -0.5;
        wx_[i] = wy_[i] = wz_[i] = 0;
        fx_[i] = fy_[i] = fz_[i] = tx_[i] = ty_[i] = tz_[i] = 0;
        return true;
    }
    return false;
}

double Silo::kinetic_energy() const {
    double e = 0;
    for (std::size_t i = 0; i < x_.size(); ++i) {
        if (!active_[i]) continue;
        e += 0.5 * m_[i] * (vx_[i] * vx_[i] + vy_[i] * vy_[i] + vz_[i] * vz_[i]);
        e += 0.5 / inv_I_[i] * (wx_[i] * wx_[i] + wy_[i] * wy_[i] + wz_[i] * wz_[i]);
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

void Silo::snapshot(std::vector<Vec3>& x, std::vector<Vec3>& v, std::vector<double>& r) const {
    x.clear(), v.clear(), r.clear();
    for (std::size_t i = 0; i < x_.size(); ++i) {
        if (!active_[i]) continue;
        x.push_back(position(i));
        v.push_back(velocity(i));
        r.push_back(r_[i]);
    }
}

std::vector<Silo::Sample> Silo::discharge(double seconds, double rate_hz,
                                          const std::function<void(double, double)>& progress,
                                          const std::function<void(double)>& snapshot,
                                          double snapshot_hz) {
    if (!(seconds > 0)) throw std::invalid_argument("discharge time must be > 0 s");
    if (!(rate_hz >= 1 && rate_hz <= 1.0 / dt_))
        throw std::invalid_argument(
            fmt::format("output rate must be 1 Hz to 1/dt, not {}", rate_hz));
    set_open(true);
    const double t0 = t_;
    const double m0 = mass_out_;
    std::vector<Sample> out{{0.0, 0.0}};
    const long per = std::max(1L, static_cast<long>(std::llround(1.0 / (rate_hz * dt_))));
    const long total = static_cast<long>(std::llround(seconds / dt_));
    const long snap = std::max(1L, static_cast<long>(std::llround(1.0 / (snapshot_hz * dt_))));
    for (long k = 0; k < total;) {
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
