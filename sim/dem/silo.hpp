// The mini-DEM of a flat-bottomed cylindrical silo with a circular aperture in its base:
// spheres, the contact model of contact.hpp for grain-grain and grain-wall contacts, analytic
// walls (the cylinder, the base plane with its hole, the hole's rim edge), velocity-Verlet
// integration, cell lists with a skin, and OpenMP threads over grains.
//
// Layout: structure of arrays, indexed by grain (a recycled grain is moved, a removed one made
// inactive). In silos of at least `sort_min_grains` grains the arrays are sorted by cell now and
// then (every `sort_every_builds` neighbour builds; cells in order of z, or of x where the grains
// span less height than that makes the cut between threads' ranges smaller), so a grain's index can
// change there; the contact histories follow. Smaller systems (the unit tests' few grains) keep
// their indices. Forces use a half neighbour list: each pair's force is computed once and goes
// straight into both grains (Newton's third law). On several threads each takes a contiguous range
// of grains; the pairs that cross from one range into a later one are computed first by the later
// range's thread, into slots that the earlier one reads after that thread's flag, and the steps
// between two serial passes (an outflow, a neighbour build) run in one parallel region. Every
// grain's terms are summed in the same order either way, so the result does not depend on the
// thread count.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <iosfwd>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "sim/dem/contact.hpp"
#include "sim/dem/silo_config.hpp"

namespace siloflux::sim::dem {

class Silo {
  public:
    explicit Silo(SiloConfig config);

    // ---- building blocks (also for tests) ----
    // Adds a grain; returns its index.
    int add_grain(Vec3 x, Vec3 v, Vec3 w, double r);
    void set_open(bool open);  // the aperture: plugged (false) or open
    void step();
    void advance(long steps);  // that many steps (on several threads, several to a parallel region)
    void run(double seconds);  // advance by the steps nearest `seconds`

    // ---- the protocol ----
    // Fills the plugged silo (rained in, or packed in at once: `fill_mode`) and lets it settle.
    // `progress(t, inserted)` is called now and then.
    void fill(const std::function<void(double t_s, int inserted)>& progress = {});
    using Sample = OutflowSample;
    // Opens the aperture (t = 0 from now) and discharges for `seconds`, sampling the mass
    // that has left at `rate_hz`, and at the end if that is not on a sample (so the last sample
    // is the mass that left in all). `progress(t, mass)` after every sample.
    // Where a discharge is: the steps since the opening, the silo's time and the mass that had
    // left at the opening. `after` is called with it once each interval's sample and snapshot
    // are taken (a checkpoint's moment); a discharge given `from` goes on from there, with the
    // silo's state loaded from that moment (load_state), and returns the samples after it.
    struct DischargeAt {
        long step = 0;
        double t0 = 0, m0 = 0;
    };
    std::vector<Sample> discharge(
        double seconds, double rate_hz,
        const std::function<void(double t_s, double mass_kg)>& progress = {},
        const std::function<void(double t_s)>& snapshot = {}, double snapshot_hz = 20,
        const std::function<void(const DischargeAt&)>& after = {},
        const DischargeAt* from = nullptr);
    // The active grains' positions, velocities and radii (for snapshots), and with `id` their
    // numbers: each grain's from its insertion (1, 2, ...), kept through the spatial sorts, so
    // that a grain can be followed from frame to frame.
    void snapshot(std::vector<Vec3>& x, std::vector<Vec3>& v, std::vector<double>& r) const;
    void snapshot(std::vector<Vec3>& x, std::vector<Vec3>& v, std::vector<double>& r,
                  std::vector<std::int64_t>& id) const;
    // Only the active grains for which keep(position, radius) holds: the aperture's layer or a
    // slice (a copy of every grain at every snapshot was a sixth of a 10^5-grain run's memory).
    void snapshot(std::vector<Vec3>& x, std::vector<Vec3>& v, std::vector<double>& r,
                  const std::function<bool(Vec3, double)>& keep) const;

    // ---- saved state (state.cpp): what a packing file holds ----
    // Everything the run's future depends on, as bytes (machine-endian doubles). A silo of the
    // same configuration that loads them goes on exactly as this one would: the same M(t), bit
    // for bit (the aperture may differ: it only matters once the silo is open). load_state
    // throws std::runtime_error on a stream that is short, of another layout or time step, or
    // whose arrays do not fit together; the silo is then not to be used.
    void save_state(std::ostream& out);
    void load_state(std::istream& in);

    // ---- state ----
    std::size_t size() const { return x_.size(); }
    bool active(std::size_t i) const { return active_[i] != 0; }
    Vec3 position(std::size_t i) const { return {x_[i], y_[i], z_[i]}; }
    Vec3 velocity(std::size_t i) const { return {motion_[i].vx, motion_[i].vy, motion_[i].vz}; }
    Vec3 omega(std::size_t i) const { return {motion_[i].wx, motion_[i].wy, motion_[i].wz}; }
    Vec3 force(std::size_t i) const { return {load_[i].fx, load_[i].fy, load_[i].fz}; }
    double radius(std::size_t i) const { return r_[i]; }
    double mass(std::size_t i) const { return m_[i]; }
    double time() const { return t_; }
    double dt() const { return dt_; }
    long steps() const { return steps_; }
    long particle_steps() const { return particle_steps_; }
    double kinetic_energy() const;
    double mass_out_kg() const { return mass_out_; }
    long grains_out() const { return grains_out_; }
    long neighbour_builds() const { return builds_; }
    // The pairs of grains that touch now (from the neighbour list: O(pairs)).
    std::size_t touching_pairs() const;
    double neighbour_build_seconds() const { return build_s_; }  // wall time in the builds so far
    long steps_in_regions() const {
        return region_steps_;
    }  // steps run several to a parallel region
    // The share of the listed pairs that reached from one thread's range into another's, over
    // all the threads' plans so far (0 if none): the pairs whose grains' data go between cores.
    double crossing_share() const {
        return planned_slots_ > 0
                   ? static_cast<double>(crossing_slots_) / static_cast<double>(planned_slots_)
                   : 0.0;
    }
    // Whether the last spatial sort put the cells in order of x (a vertical cut between the
    // threads' ranges) rather than of z (a horizontal one).
    bool sorted_by_x() const { return sorted_by_x_; }
    const SiloConfig& config() const { return cfg_; }
    // Solid fraction inside r < rmax, zlo < z < zhi, by point sampling (`points`, seeded).
    double packing_fraction(double rmax, double zlo, double zhi, int points = 200000) const;
    // Height of the column's top: the highest grain resting in the silo (z > 0, |v| small).
    double bed_height() const;

  private:
    // Forces and torques; with kick_h > 0 also the half kick v += kick_h F/m, w += kick_h T/I.
    void compute_forces(double kick_h = 0);
    // A batch of touching pairs (lower grain i, list slot k) and their results: the force on i,
    // n x F_t, the rolling torque on i and the new shear displacement. Each thread has its own.
    // Its length is padded to a multiple of `lanes` with copies of its last pair, so that every
    // pair goes through the same vector code whatever its place in the batch (and so the result
    // does not depend on the thread count); the copies' results are not used.
    struct PairBatch {
        static constexpr std::size_t lanes = 8;
        std::vector<int> i, k;
        std::vector<double> fx, fy, fz, cx, cy, cz, rx, ry, rz, sx, sy, sz;
        std::size_t n = 0;  // the pairs (without the padding)
        // Per grain of a block of the force pass: the end of its pairs in the batch, and the
        // first slot of its pairs that reach into a later range.
        std::vector<std::size_t> grain_end, grain_split;
        std::vector<int> own;    // a block's slots: the lower grain of each
        std::vector<int> touch;  // a block's slots: 1 if the pair touches
        std::vector<int> upper;  // a block's slots on several threads: the upper grain scanned
        void reserve(std::size_t pairs);  // room for `pairs` more than n, and the padding
        void pad();
    };
    // The force pass over grains [b, e) (forces.cpp): their start, then block by block the pairs
    // computed and the grains summed.
    double force_range(std::size_t b, std::size_t e, std::size_t cross_slot, double kick_h,
                       PairBatch& batch, int tid, long gen);
    void begin_range(std::size_t from, std::size_t to, std::size_t b);
    void ask_front(std::size_t lo, std::size_t hi);
    void start_front(std::size_t i0, std::size_t i1, std::size_t e, std::size_t b,
                     std::size_t& front);
    void take_reaction(std::size_t j, double rj, Vec3 f, Vec3 c, Vec3 roll);
    std::size_t compute_block(std::size_t i0, std::size_t e, PairBatch& batch);
    double sum_block(std::size_t i0, std::size_t i1, std::size_t& cross_slot, double kick_h,
                     const PairBatch& batch, bool& slots_ready, int tid, long gen);
    double force_share(int tid, long gen, double kick_h);
    void crossing_pairs(int tid,
                        PairBatch& batch);  // those into thread tid's range, into the slots
    bool crossing_ready(int tid,
                        long gen) const;  // whether the later threads' slots of pass gen are ready
    double wait_crossing(int tid, long gen) const;  // until they are; seconds
    void sync_cross_history();  // the crossing pairs' histories back into nb_xi_
    std::size_t split_at(std::size_t i, std::size_t e) const;
    void plan_ranges(int nt);  // cut_ranges, then plan_crossing
    void cut_ranges(int nt);
    void plan_crossing(int nt);
    bool plan_holds(
        int nt) const;  // whether plan_ranges' plan is still good for a pass on nt threads
    struct GrainState {
        Vec3 x, v, w;
        double r, m;
    };
    GrainState grain(std::size_t i) const {
        return {{x_[i], y_[i], z_[i]},
                {motion_[i].vx, motion_[i].vy, motion_[i].vz},
                {motion_[i].wx, motion_[i].wy, motion_[i].wz},
                r_[i],
                m_[i]};
    }
    // The batch's pairs; batch.k indexes J (the upper grains) and XI (their shear histories).
    void pair_kernel(PairBatch& batch, const int* J, Vec3* XI);
    void scan_block(std::size_t K0, std::size_t K1, const int* upper,
                    PairBatch& batch);  // upper: from slot K0
    void wall_contacts(std::size_t i, const GrainState& gi, Vec3& F, Vec3& T);
    void finish_grain(std::size_t i, Vec3 F, Vec3 T, double kick_h);
    // Velocity Verlet's half kick of grain i by force F and torque T: v += h F/m, w += h T/I
    // (the first half in the drift, the second in the force pass).
    [[gnu::always_inline]] void kick(std::size_t i, double h, Vec3 F, Vec3 T) {
        const double im = inv_mass(i), iI = inv_inertia(i);
        Motion& u = motion_[i];
        u.vx += h * F.x * im, u.vy += h * F.y * im, u.vz += h * F.z * im;
        u.wx += h * T.x * iI, u.wy += h * T.y * iI, u.wz += h * T.z * iI;
    }
    // 1/m and 1/I of grain i (a solid sphere: I = 2/5 m r^2), worked out where they are needed
    // from m and r, which the pairs have read already: kept in arrays of their own, they were two
    // more streams read from memory at every kick in a silo larger than the cache, which cost
    // more than the divisions (docs/dem.md, "Scale").
    [[gnu::always_inline]] double inv_mass(std::size_t i) const { return 1.0 / m_[i]; }
    [[gnu::always_inline]] double inv_inertia(std::size_t i) const {
        return 1.0 / (0.4 * m_[i] * r_[i] * r_[i]);
    }
    struct alignas(64) DriftCounts {  // (a line each: each thread writes its own)
        long active = 0, below = 0, far = 0;
        DriftCounts& operator+=(const DriftCounts& o) {
            active += o.active, below += o.below, far += o.far;
            return *this;
        }
    };
    std::vector<DriftCounts>
        drift_counts_;  // each thread's, two sets (team_steps: by the step's parity)
    DriftCounts drift(std::size_t b, std::size_t e, double h);
    void finish_step(const DriftCounts& c);
    long team_steps(long n);
    // The neighbour build (neighbours.cpp): the grains' extent in z, the cell grid over it, the
    // spatial sort when due, the grains into cells, each grain's row, the rows into the list.
    void build_neighbours();
    std::pair<double, double> z_extent();
    void set_grid(double zmax);
    std::array<std::size_t, 3> cell_xyz(std::size_t i) const;
    std::size_t cell_of(std::size_t i) const;
    std::size_t cells() const;
    void sort_by_cells(double zmin, double zmax);
    int bin_grains(std::vector<std::size_t>& cell_idx);  // returns the most grains in a cell
    void find_rows(std::size_t t, std::size_t b, std::size_t e,
                   const std::vector<std::size_t>& cell_idx, int most);
    void pack_rows();
    void sort_grains(const std::vector<std::size_t>& key);
    void handle_outflow();
    bool place_on_top(std::size_t i);
    int insert_layer(int count, double z0, std::mt19937_64& rng);
    void insert_pack(std::mt19937_64& rng);  // all grains at once, in pack_region()
    double draw_radius(std::mt19937_64& rng) const;
    void reserve_grains(std::size_t n);
    // The snapshots' one loop: the active grains that `keep`, their ids too if `id`.
    void snapshot_of(std::vector<Vec3>& x, std::vector<Vec3>& v, std::vector<double>& r,
                     std::vector<std::int64_t>* id,
                     const std::function<bool(Vec3, double)>& keep) const;

    SiloConfig cfg_;
    PairProps props_;
    double dt_ = 0, t_ = 0, build_s_ = 0;
    long steps_ = 0, particle_steps_ = 0, builds_ = 0, region_steps_ = 0, grains_out_ = 0,
         last_sort_ = -1000000;
    static constexpr std::size_t sort_min_grains = 512;
    static constexpr double removed_z =
        -1e100;  // where a removed grain is put (squares stay finite)
    static constexpr long sort_every_builds = 25;
    int team() const;
    // Thread t's grains in a pass of an nt-thread team: its range in the force pass where one is
    // planned for nt threads and this many grains, else an even share by index.
    std::pair<std::size_t, std::size_t> span(std::size_t t, std::size_t nt) const;
    template <class F>
    void on_spans(F&& f);
    // The lowest and highest z of a thread's active grains (the build's grid), a cache line each.
    struct alignas(64) Extent {
        double lo = std::numeric_limits<double>::max(), hi = 0;
    };
    bool parallel() const {
        return cfg_.threads > 1 &&
               x_.size() >= cfg_.min_grains_per_thread * static_cast<std::size_t>(cfg_.threads);
    }
    double mass_out_ = 0;
    bool sorted_by_x_ = false;
    std::size_t crossing_slots_ = 0, planned_slots_ = 0;  // summed over the plans (crossing_share)
    bool open_ = false, forces_valid_ = false, rebuild_ = true;
    double R_cyl_, R_hole_, skin_, z_out_;
    std::mt19937_64 rng_;

    std::vector<double> x_, y_, z_;
    // A grain's velocity and angular velocity side by side, and its force and torque: the passes
    // that go through the grains in order read or write all six together, one stream from memory
    // where six arrays were six, more than the processor's prefetchers follow at once
    // (docs/dem.md, "Scale").
    struct Motion {
        double vx = 0, vy = 0, vz = 0, wx = 0, wy = 0, wz = 0;
    };
    std::vector<Motion> motion_;
    struct Load {
        double fx = 0, fy = 0, fz = 0, tx = 0, ty = 0, tz = 0;
    };
    std::vector<Load> load_;
    // Their six in the order a saved state holds them, as six arrays (state.cpp).
    static constexpr std::array<double Motion::*, 6> motion_saved{
        &Motion::vx, &Motion::vy, &Motion::vz, &Motion::wx, &Motion::wy, &Motion::wz};
    static constexpr std::array<double Load::*, 6> load_saved{&Load::fx, &Load::fy, &Load::fz,
                                                              &Load::tx, &Load::ty, &Load::tz};
    std::vector<double> r_, m_;
    std::vector<std::uint8_t> active_;
    std::vector<std::int64_t> id_;      // each grain's number from its insertion (snapshots only)
    std::vector<double> x0_, y0_, z0_;  // positions at the last neighbour build

    // How an array of the saved state goes with the grains: not at all, one element a grain,
    // three a grain (the wall histories), or one a grain while it has a grain's length (the
    // threads' work estimate, made again by their next plan when it has not).
    enum class PerGrain : std::uint8_t { no, one, three, one_if_sized };
    // The elements a grain has in such an array (0 for one not per grain).
    static constexpr std::size_t elements(PerGrain p) {
        return p == PerGrain::no ? 0 : p == PerGrain::three ? 3 : 1;
    }
    // Every array of the saved state, in the order the file holds them, each with how it goes
    // with the grains: the one list that the state's save and load, reserve_grains, the spatial
    // sort and the loaded state's length checks go through, so that an array added to the silo
    // cannot be left out of one of them (a grain's array the sort forgot puts one grain's data on
    // another).
    template <class F>
    void each_state_array(F&& f) {
        using P = PerGrain;
        f(x_, P::one);
        f(y_, P::one);
        f(z_, P::one);
        f(motion_, P::one);
        f(load_, P::one);
        f(r_, P::one);
        f(m_, P::one);
        f(x0_, P::one);
        f(y0_, P::one);
        f(z0_, P::one);
        f(active_, P::one);
        f(id_, P::one);
        f(nb_start_, P::no);
        f(nb_j_, P::no);
        f(nb_xi_, P::no);
        f(wall_xi_, P::three);
        f(touching_, P::one_if_sized);
        f(cell_start_, P::no);
        f(cell_items_, P::no);
    }

    // Half neighbour list (CSR, j > i) with one shear displacement per pair (i's view).
    std::vector<std::size_t> nb_start_;
    std::vector<int> nb_j_;
    std::vector<Vec3> nb_xi_;
    // Threads: the results of the crossing pairs at the current step (force on i, n x F_t, rolling
    // torque on i), only the touching ones, packed (the other thread reads fewer lines); crossing
    // pair q's is cross_res_[cross_at_[q]], the last entry the zero result of a pair not touching.
    struct CrossResult {
        Vec3 f, c, roll;
    };
    std::vector<CrossResult> cross_res_;
    std::vector<std::uint32_t> cross_at_;
    std::vector<PairBatch> batches_;  // one per thread
    // Threads: each grain's touching pairs at the last step (in its own range), the ranges and
    // the crossing pairs.
    std::vector<std::uint32_t> touching_;
    std::vector<std::size_t>
        range_start_;  // thread t: grains [range_start_[t], range_start_[t + 1])
    std::vector<double>
        range_time_;  // each thread's time in the force pass since the last plan, less its
                      // waits: thread t's at t * ready_stride (a line of its own)
    std::vector<std::pair<std::size_t, std::size_t>> cross_;  // (i, k) of the pairs between ranges
    std::vector<std::size_t> cross_begin_;  // range t's crossing pairs start at cross_begin_[t]
    std::vector<std::size_t> cross_in_start_,
        cross_in_;  // for each j: its crossing pairs, as slots
    // The crossing pairs' upper grains and, while cross_xi_live_, their shear histories (then
    // those in nb_xi_ are stale): each is computed by the thread of its upper grain, which keeps
    // the history in lines the lower grain's thread never writes.
    std::vector<int> cross_j_;
    std::vector<std::size_t> cross_own_start_,
        cross_own_;  // thread t's: cross_own_[cross_own_start_[t]...]
    std::vector<Vec3> cross_xi_;
    bool cross_xi_live_ = false;
    // Thread t's crossing slots are ready for the threaded force pass whose count (force_gen_) is
    // in ready_[t * ready_stride], and ready_[t * ready_stride + 1] holds how many of them touch.
    // The stride keeps two threads' flags 128 bytes apart, never in one cache line.
    static constexpr std::size_t ready_stride = 16;
    std::vector<long> ready_;
    long force_gen_ = 0;
    long plan_build_ = -1;  // the neighbour build the ranges were planned at
    // The build's scratch (find_rows, then pack_rows): each thread's rows, flat and in grain
    // order over its span [b, e) (their upper grains, and the shear histories that are not zero,
    // kept from the old list), and each grain's row length. Kept between builds, their capacity
    // reused (a vector a grain cost about 0.3 KB a grain at 10^5 grains), and given back while
    // the spatial sort runs.
    struct RowBuffer {
        std::size_t b = 0, e = 0;
        std::vector<int> j;
        struct Kept {
            std::uint32_t at;  // the pair's place in j
            Vec3 xi;           // its shear history from the old list
        };
        std::vector<Kept> kept;
    };
    std::vector<RowBuffer> row_buf_;
    std::size_t pairs_at_build_ = 0;  // the pairs in the list at the last build
    std::vector<std::uint32_t> row_len_;
    // Wall contacts: base plane, rim edge, cylinder (one history each per grain).
    std::vector<Vec3> wall_xi_;

    // Cell grid.
    double cell_ = 0, gx0_ = 0, gy0_ = 0, gz0_ = 0;
    int nx_ = 0, ny_ = 0, nz_ = 0;
    std::vector<int> cell_start_, cell_items_;
};

}  // namespace siloflux::sim::dem
