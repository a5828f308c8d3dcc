// The half neighbour list (cell grid, skin) and the spatial sort of the grains.
#include "sim/dem/silo.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <thread>
#include <type_traits>

#ifdef _OPENMP
#include <omp.h>
#endif

#include "sim/dem/hot.hpp"
#include "sim/dem/thread_plan.hpp"

namespace siloflux::sim::dem {

using detail::LinePrefetcher;
using detail::prefetch_write;

// ---- neighbours ----------------------------------------------------------------------------

namespace {
// Whether a shear history is not zero. (A pair that stopped touching has its history multiplied
// by 0, which leaves -0.0 where it was negative: that is zero here, as in the sort's renumbering.
// Its next contact adds a displacement to it, the same sum from -0.0 as from 0.0.)
bool nonzero(const Vec3& h) { return h.x != 0 || h.y != 0 || h.z != 0; }

// Room for `need` elements in v, grown by a quarter when it runs out (a vector doubles, and the
// list and the build's rows, the largest arrays of a wide silo, then held up to twice what they
// used: docs/dem.md, "Scale"). The elements are not touched.
template <class V>
void room_for(V& v, std::size_t need) {
    if (v.capacity() < need) v.reserve(std::max(need, v.capacity() + v.capacity() / 4));
}
}  // namespace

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
    const auto [zmin, zmax] = z_extent();
    set_grid(zmax);
    if (N >= sort_min_grains && builds_ - last_sort_ >= sort_every_builds)
        sort_by_cells(zmin, zmax);
    std::vector<std::size_t> cell_idx(N);
    const int most = bin_grains(cell_idx);
    // Pass 1: candidates per grain; pass 2: fill, sorted by j, carrying the shear history of
    // contacts that existed before.
    // The rows' buffers are kept between builds: their capacity is reused, no allocation per
    // build.
    row_len_.assign(N, 0);
    row_buf_.resize(static_cast<std::size_t>(std::max(1, team())));
    for (auto& rb : row_buf_) rb.b = rb.e = 0;
    on_spans(
        [&](std::size_t t, std::size_t b, std::size_t e) { find_rows(t, b, e, cell_idx, most); });
    pack_rows();
}

std::pair<double, double> Silo::z_extent() {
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
    return {zmin, zmax};
}

void Silo::set_grid(double zmax) {
    cell_ = 2.0 * cfg_.max_radius() + skin_;
    gx0_ = gy0_ = -R_cyl_ - cell_;
    gz0_ = z_out_ - cell_;
    nx_ = ny_ = static_cast<int>(std::ceil((2 * R_cyl_ + 2 * cell_) / cell_)) + 1;
    nz_ = static_cast<int>(std::ceil((zmax - gz0_ + cell_) / cell_)) + 1;
}

// Grain i's cell, as (x, y, z) indices, and as one index in order of z, then y, then x.
[[gnu::always_inline]] inline std::array<std::size_t, 3> Silo::cell_xyz(std::size_t i) const {
    return {
        static_cast<std::size_t>(std::clamp(static_cast<int>((x_[i] - gx0_) / cell_), 0, nx_ - 1)),
        static_cast<std::size_t>(std::clamp(static_cast<int>((y_[i] - gy0_) / cell_), 0, ny_ - 1)),
        static_cast<std::size_t>(std::clamp(static_cast<int>((z_[i] - gz0_) / cell_), 0, nz_ - 1))};
}

[[gnu::always_inline]] inline std::size_t Silo::cell_of(std::size_t i) const {
    const auto c = cell_xyz(i);
    return (c[2] * static_cast<std::size_t>(ny_) + c[1]) * static_cast<std::size_t>(nx_) + c[0];
}

std::size_t Silo::cells() const {
    return static_cast<std::size_t>(nx_) * static_cast<std::size_t>(ny_) *
           static_cast<std::size_t>(nz_);
}

void Silo::sort_by_cells(double zmin, double zmax) {
    const std::size_t N = x_.size(), ncell = cells();
    const auto ny = static_cast<std::size_t>(ny_), nz = static_cast<std::size_t>(nz_);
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

int Silo::bin_grains(std::vector<std::size_t>& cell_idx) {
    const std::size_t N = x_.size(), ncell = cells();
    cell_start_.assign(ncell + 1, 0);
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
    return most;
}

// The rows of grains [b, e): the grains within the skin of each, above it in index, sorted, with
// the shear histories of the contacts that were in its old row.
SILOFLUX_HOT void Silo::find_rows(std::size_t t, std::size_t b, std::size_t e,
                                  const std::vector<std::size_t>& cell_idx, int most) {
    auto& buf = row_buf_[t];
    buf.b = b, buf.e = e;
    buf.j.clear();
    buf.kept.clear();
    if (buf.j.capacity() == 0 &&
        pairs_at_build_ > 0) {  // (released by the sort: room for about the
        // rows of the last build, this span's share and a sixteenth, made once)
        const std::size_t share = pairs_at_build_ * (e - b) / std::max<std::size_t>(1, x_.size());
        buf.j.reserve(share + share / 16);
    }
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
        if (!active_[i]) continue;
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
                        n +=
                            static_cast<std::size_t>(ddx * ddx + ddy * ddy + ddz * ddz < cut * cut);
                    }
                }
        std::sort(found.begin(), found.begin() + static_cast<std::ptrdiff_t>(n));
        const std::size_t at = buf.j.size();
        room_for(buf.j, at + n);
        buf.j.insert(buf.j.end(), found.begin(), found.begin() + static_cast<std::ptrdiff_t>(n));
        row_len_[i] = static_cast<std::uint32_t>(n);
        // Merge with the old row (sorted by j as well), through local pointers: the stores into
        // the row made the compiler load its size and the old list's data again at every slot.
        // Only the histories that are not zero are kept, with their slot in the buffer (most listed
        // pairs do not touch: a full array of histories beside the old list was the largest
        // thing a wide silo's build held).
        if (i + 1 < nb_start_.size()) {
            const int* old_j = nb_j_.data();
            const Vec3* old_xi = nb_xi_.data();
            const int* nj = buf.j.data() + at;
            std::size_t k = 0;
            for (std::size_t o = nb_start_[i], o1 = nb_start_[i + 1]; o < o1 && k < n; ++o) {
                const int j = old_j[o];
                while (k < n && nj[k] < j) ++k;
                if (k < n && nj[k] == j && nonzero(old_xi[o]))
                    buf.kept.push_back({static_cast<std::uint32_t>(at + k), old_xi[o]});
            }
        }
    }
}

// The rows into the CSR list, and the positions they were found at.
void Silo::pack_rows() {
    const std::size_t N = x_.size();
    nb_start_.assign(N + 1, 0);
    for (std::size_t i = 0; i < N; ++i) nb_start_[i + 1] = nb_start_[i] + row_len_[i];
    const std::size_t pairs = nb_start_[N];
    pairs_at_build_ = pairs;
    room_for(nb_j_, pairs);
    room_for(nb_xi_, pairs);
    nb_j_.resize(pairs);
    nb_xi_.resize(pairs);
    x0_.resize(N), y0_.resize(N), z0_.resize(N);
    on_spans([&](std::size_t t, std::size_t b, std::size_t e) {
        // A thread's buffer holds the rows of the span it found, in order: they go to one
        // stretch of the list (the spans are the same in both passes: nothing changes them).
        const auto& buf = row_buf_[t];
        const std::size_t at = nb_start_[buf.b];
        std::copy(buf.j.begin(), buf.j.end(), nb_j_.begin() + static_cast<std::ptrdiff_t>(at));
        std::fill(nb_xi_.begin() + static_cast<std::ptrdiff_t>(at),
                  nb_xi_.begin() + static_cast<std::ptrdiff_t>(at + buf.j.size()), Vec3{});
        for (const auto& h : buf.kept) nb_xi_[at + h.at] = h.xi;
        for (std::size_t i = b; i < e; ++i) x0_[i] = x_[i], y0_[i] = y_[i], z0_[i] = z_[i];
    });
}

// Renumbers the grains in the order of `key` (stable), so that a thread's range of indices is a
// compact region of the silo and its grains' neighbours are mostly its own: without it, grains
// mixed by the flow (and recycled ones) put every cache line in both cores' caches, and two
// threads ran slower than one. Contact histories follow their pairs into the new numbering.
void Silo::sort_grains(const std::vector<std::size_t>& key) {
    const std::size_t N = x_.size();
    // The build's rows are not needed until after the sort: their room is given back while it
    // holds its copies, the moment of a run's largest memory (docs/dem.md, "Scale").
    for (auto& rb : row_buf_) std::vector<int>().swap(rb.j), decltype(rb.kept)().swap(rb.kept);
    std::vector<std::size_t> perm(N);  // new -> old
    for (std::size_t i = 0; i < N; ++i) perm[i] = i;
    std::stable_sort(perm.begin(), perm.end(),
                     [&](std::size_t a, std::size_t b) { return key[a] < key[b]; });
    std::vector<std::size_t> inv(N);  // old -> new
    for (std::size_t i = 0; i < N; ++i) inv[perm[i]] = i;
    // Every per-grain array, an element of each grain at a time (the wall histories one wall at
    // a time: a copy of a third of them).
    each_state_array([&](auto& a, PerGrain per) {
        const std::size_t k = elements(per);
        if (k == 0 || (per == PerGrain::one_if_sized && a.size() != N)) return;
        if (a.size() != k * N) throw std::logic_error("a grain's array of another length");
        std::vector<typename std::decay_t<decltype(a)>::value_type> old(N);
        for (std::size_t w = 0; w < k; ++w) {
            for (std::size_t i = 0; i < N; ++i) old[i] = a[k * i + w];
            for (std::size_t i = 0; i < N; ++i) a[k * i + w] = old[perm[i]];
        }
    });
    // The pairs with a shear history, renumbered: kept under the lower new index; seen from the
    // other grain, the shear displacement is the opposite.
    if (nb_start_.size() != N + 1) return;
    // (Flat, then sorted by the pair: a vector a grain cost more than the pairs themselves.)
    struct Kept {
        std::uint32_t a;
        int b;
        Vec3 xi;
    };
    std::vector<Kept> kept;
    {
        std::size_t with_history = 0;  // (counted first: the vector is made once, to size)
        for (const Vec3& xi : nb_xi_) with_history += nonzero(xi);
        kept.reserve(with_history);
    }
    for (std::size_t a = 0; a < N; ++a)
        for (std::size_t k = nb_start_[a]; k < nb_start_[a + 1]; ++k) {
            const Vec3 xi = nb_xi_[k];
            if (!nonzero(xi)) continue;
            std::size_t A = inv[a], B = inv[static_cast<std::size_t>(nb_j_[k])];
            if (A < B)
                kept.push_back({static_cast<std::uint32_t>(A), static_cast<int>(B), xi});
            else
                kept.push_back({static_cast<std::uint32_t>(B), static_cast<int>(A), -xi});
        }
    std::sort(kept.begin(), kept.end(),
              [](const Kept& p, const Kept& q) { return p.a != q.a ? p.a < q.a : p.b < q.b; });
    nb_start_.assign(N + 1, 0);
    for (const auto& p : kept) ++nb_start_[p.a + 1];
    for (std::size_t i = 0; i < N; ++i) nb_start_[i + 1] += nb_start_[i];
    nb_j_.resize(kept.size());
    nb_xi_.resize(kept.size());
    for (std::size_t o = 0; o < kept.size(); ++o) nb_j_[o] = kept[o].b, nb_xi_[o] = kept[o].xi;
}

std::size_t Silo::touching_pairs() const {
    std::size_t n = 0;
    for (std::size_t i = 0; i + 1 < nb_start_.size(); ++i) {
        if (!active_[i]) continue;
        for (std::size_t k = nb_start_[i]; k < nb_start_[i + 1]; ++k) {
            const auto j = static_cast<std::size_t>(nb_j_[k]);
            if (!active_[j]) continue;
            const double dx = x_[i] - x_[j], dy = y_[i] - y_[j], dz = z_[i] - z_[j],
                         rr = r_[i] + r_[j];
            n += dx * dx + dy * dy + dz * dz < rr * rr;
        }
    }
    return n;
}

}  // namespace siloflux::sim::dem
