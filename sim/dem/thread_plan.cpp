// The thread plan: each thread's range of grains, the pairs that cross two ranges, and the flags
// by which a thread knows another's crossing pairs are ready.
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
#include "sim/dem/thread_plan.hpp"

namespace siloflux::sim::dem {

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
    cut_ranges(nt);
    plan_crossing(nt);
    plan_build_ = builds_;
}

// The threads' ranges: contiguous, each with an equal share of the estimated work.
void Silo::cut_ranges(int nt) {
    const std::size_t N = x_.size();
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
}

void Silo::plan_crossing(int nt) {
    const std::size_t N = x_.size();
    const auto nts = static_cast<std::size_t>(nt);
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
}

}  // namespace siloflux::sim::dem
