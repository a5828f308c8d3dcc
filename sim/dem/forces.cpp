// The force pass: the pairs in vector batches, the walls, the sums in one fixed order per grain
// (so one thread and several give identical results), and the second half kick.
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

#ifdef _OPENMP
#include <omp.h>
#endif

#include "sim/dem/hot.hpp"
#include "sim/dem/thread_plan.hpp"
#include "sim/dem/walls.hpp"

namespace siloflux::sim::dem {

using detail::LinePrefetcher;
using detail::prefetch_line;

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
    const Motion* __restrict V = motion_.data();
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
            const Vec3 wi{V[i].wx, V[i].wy, V[i].wz}, wj{V[j].wx, V[j].wy, V[j].wz};
            const Vec3 wsum = ri * wi + rj * wj;
            const Vec3 vrel = (Vec3{V[i].vx, V[i].vy, V[i].vz} - Vec3{V[j].vx, V[j].vy, V[j].vz}) -
                              cross(wsum, n);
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

// The walls' forces and torques on grain i (walls.hpp), added to F and T.
[[gnu::always_inline]] inline void Silo::wall_contacts(std::size_t i, const GrainState& gi, Vec3& F,
                                                       Vec3& T) {
    dem::wall_contacts({gi.x, gi.v, gi.w, gi.r, gi.m}, {R_cyl_, R_hole_, open_}, &wall_xi_[3 * i],
                       props_, dt_, cfg_.material.mu_s, cfg_.material.mu_r, F, T);
}

// Stores grain i's force and torque and, with kick_h > 0, gives it the step's second half kick
// (while the grain is in cache).
[[gnu::always_inline]] inline void Silo::finish_grain(std::size_t i, Vec3 F, Vec3 T,
                                                      double kick_h) {
    load_[i] = {F.x, F.y, F.z, T.x, T.y, T.z};
    if (kick_h > 0) kick(i, kick_h, F, T);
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
// Grain j's part of a pair's result (force f and n x F_t = c on i, rolling torque roll on i): the
// opposite force, the torque -r_j c (the tangential force acts at j's contact point too, on the
// other side) and the opposite rolling torque.
[[gnu::always_inline]] inline void Silo::take_reaction(std::size_t j, double rj, Vec3 f, Vec3 c,
                                                       Vec3 roll) {
    Load& l = load_[j];
    l.fx = l.fx - f.x, l.fy = l.fy - f.y, l.fz = l.fz - f.z;
    l.tx = (l.tx - rj * c.x) - roll.x;
    l.ty = (l.ty - rj * c.y) - roll.y;
    l.tz = (l.tz - rj * c.z) - roll.z;
}

// Grains [from, to) of the range that begins at b: gravity, and the crossing pairs from earlier
// ranges (i < b, j), in increasing i: the start of each grain's sum. The force pass starts a grain
// just before the first block that adds to it (start_front), not all of them in a pass of their
// own: in a silo whose state is larger than the cache, that pass wrote every grain's force lines
// out to memory and the blocks read them back (docs/dem.md, "Scale").
[[gnu::always_inline]] inline void Silo::begin_range(std::size_t from, std::size_t to,
                                                     std::size_t b) {
    const double g = cfg_.g;
    for (std::size_t j = from; j < to; ++j) {
        load_[j] = {0, 0, -m_[j] * g, 0, 0, 0};
        if (b == 0 || !active_[j]) continue;
        const double rj = r_[j];
        for (std::size_t q = cross_in_start_[j]; q < cross_in_start_[j + 1]; ++q) {
            const CrossResult& res = cross_res_[cross_at_[cross_in_[q]]];
            take_reaction(j, rj, res.f, res.c, res.roll);
        }
    }
}

// The grains the block [i0, i1) of a range ending at e writes to (its own, and the upper grains
// of its pairs, which are in increasing j in each row), started if they are not yet: `front` is
// the first grain not started.
[[gnu::always_inline]] inline void Silo::start_front(std::size_t i0, std::size_t i1, std::size_t e,
                                                     std::size_t b, std::size_t& front) {
    std::size_t need = i1;
    for (std::size_t i = i0; i < i1; ++i)
        if (nb_start_[i + 1] > nb_start_[i])
            need = std::max(need, static_cast<std::size_t>(nb_j_[nb_start_[i + 1] - 1]) + 1);
    need = std::min(need, e);
    if (need > front) begin_range(front, need, b), front = need;
}

// The block of grains from i0 (about block_slots listed pairs, ending by e): its touching pairs
// found (scan_block) and computed (pair_kernel) into `batch`. Returns the block's end.
[[gnu::always_inline]] inline std::size_t Silo::compute_block(std::size_t i0, std::size_t e,
                                                              PairBatch& batch) {
    constexpr std::size_t block_slots = 512;  // listed pairs per block: about 230 touching
    const std::size_t N = x_.size();
    const bool count = touching_.size() == N;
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
    return i1;
}

// Each grain of the block [i0, i1) in order: its pairs, its share to each j, its outgoing crossing
// pairs (waiting, at the first, for the later range's flag unless `slots_ready`), the walls, the
// kick. Returns the seconds waited.
[[gnu::always_inline]] inline double Silo::sum_block(std::size_t i0, std::size_t i1,
                                                     std::size_t& cross_slot, double kick_h,
                                                     const PairBatch& batch, bool& slots_ready,
                                                     int tid, long gen) {
    double waited = 0;
    std::size_t p = 0;
    for (std::size_t i = i0; i < i1; ++i) {
        const std::size_t ks = batch.grain_split[i - i0], k1 = nb_start_[i + 1];
        const std::size_t slot0 = cross_slot;
        cross_slot += k1 - ks;
        if (!active_[i]) continue;
        const GrainState gi = grain(i);
        const Load& l = load_[i];
        Vec3 F{l.fx, l.fy, l.fz}, T{l.tx, l.ty, l.tz};
        for (const std::size_t pe = batch.grain_end[i - i0]; p < pe; ++p) {
            const Vec3 f{batch.fx[p], batch.fy[p], batch.fz[p]},
                c{batch.cx[p], batch.cy[p], batch.cz[p]};
            const Vec3 roll{batch.rx[p], batch.ry[p], batch.rz[p]};
            F = F + f;
            T = T - gi.r * c + roll;
            const auto j = static_cast<std::size_t>(nb_j_[static_cast<std::size_t>(batch.k[p])]);
            take_reaction(j, r_[j], f, c, roll);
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
    return waited;
}

// The lines of grains [lo, hi) that the next blocks' pairs gather as their upper grains (the
// positions, radii, masses and velocities) and whose sums they start (the loads), asked for ahead.
// In the sort's order a grain's upper neighbours reach a slab of the silo ahead of the grain (its
// neighbours at the next x or z), so each block first reads the lines of the next stretch of that
// front, grains the sweep has not touched this step: in a state larger than the cache, from memory,
// in an order the hardware's prefetch, which follows the sweep's own streams, does not foresee.
// Only a hint: nothing depends on it but the time (docs/dem.md, "Scale").
[[gnu::always_inline]] inline void Silo::ask_front(std::size_t lo, std::size_t hi) {
    if (hi <= lo) return;
    // (A line's address is taken as a number: its start may lie before the array's.)
    auto lines = [lo, hi](const auto* a, bool write) {
        constexpr std::uintptr_t line = 64;
        const auto end = reinterpret_cast<std::uintptr_t>(a + hi);
        for (auto u = reinterpret_cast<std::uintptr_t>(a + lo) / line * line; u < end; u += line)
            prefetch_line(reinterpret_cast<const char*>(u), write);
    };
    for (const std::vector<double>* a : {&x_, &y_, &z_, &r_, &m_}) lines(a->data(), false);
    lines(motion_.data(), false);
    lines(load_.data(), true);
}

SILOFLUX_HOT double Silo::force_range(std::size_t b, std::size_t e, std::size_t cross_slot,
                                      double kick_h, PairBatch& batch, int tid, long gen) {
    const std::size_t N = x_.size();
    std::size_t front = b;  // grains [b, front) have the start of their sums (begin_range)
    bool slots_ready = e == N;
    double waited = 0;
    // Once the later threads' flags are up, the lines this range will read from their caches (the
    // packed results) and those of its crossing grains, which it will write (the kick, then the
    // drift) and which the other core read, are asked for ahead: 40 a block, so that their way
    // between the cores overlaps the blocks before the crossing grains (docs/dem.md, "Speed").
    const auto tt = static_cast<std::size_t>(tid);
    bool flags_seen = e == N || cross_begin_[tt] == cross_begin_[tt + 1];  // (nothing to ask for)
    LinePrefetcher ahead;
    std::size_t asked = b;  // the grains below it asked for by ask_front
    for (std::size_t i0 = b; i0 < e;) {
        if (!flags_seen && (flags_seen = crossing_ready(tid, gen))) {
            const std::size_t nts = ready_.size() / ready_stride;
            for (std::size_t u = tt + 1; u < nts; ++u)
                ahead.add(
                    cross_res_.data() + cross_own_start_[u],
                    static_cast<std::size_t>(ready_[u * ready_stride + 1]) * sizeof(CrossResult),
                    false);
            const std::size_t f = cross_[cross_begin_[tt]].first;
            ahead.add(motion_.data() + f, (e - f) * sizeof(Motion), true);
            for (const std::vector<double>* a : {&x_, &y_, &z_})
                ahead.add(a->data() + f, (e - f) * sizeof(double), true);
        }
        ahead.issue(40);
        const std::size_t i1 = compute_block(i0, e, batch);
        start_front(i0, i1, e, b, front);
        // (about two blocks' worth of the front: each line asked for once, a block or two ahead)
        const std::size_t to = std::min(e, front + 2 * (i1 - i0));
        ask_front(std::max(asked, front), to);
        asked = std::max(asked, to);
        waited += sum_block(i0, i1, cross_slot, kick_h, batch, slots_ready, tid, gen);
        i0 = i1;
    }
    return waited;
}

}  // namespace siloflux::sim::dem
