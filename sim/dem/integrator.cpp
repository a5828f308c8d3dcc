// Velocity Verlet: the first half kick and the drift, the outflow, the force pass (which gives the
// second half kick), and runs of steps on the threads' team.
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
        const Load& l = load_[i];
        kick(i, ha, {l.fx, l.fy, l.fz}, {l.tx, l.ty, l.tz});
        const Motion& u = motion_[i];
        x_[i] += dta * u.vx, y_[i] += dta * u.vy, z_[i] += dta * u.vz;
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

}  // namespace siloflux::sim::dem
