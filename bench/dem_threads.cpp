// The mini-DEM's speed-up from one thread to two: one silo filled once, then the same discharge
// run from copies of it on one thread pinned to the first CPU, on one thread pinned to the second,
// and on two threads, interleaved, the order rotating (these machines drift by tens of percent).
// The two CPUs of this project's virtual machines need not be equally fast: one measured 20-30 %
// slower than the other, in compute and in memory latency, and which one is slower changed within
// minutes. So a one-thread run unpinned measures whichever CPU it landed on, and the speed-up is
// taken against the mean of the two pinned one-thread runs of the same repeat: that is what two
// threads would reach at perfect scaling divided by two. Also printed: against each CPU alone.
// Before each repeat it times how long a cache line takes to go from one CPU to the other (two
// threads pass a counter back and forth): the pairs that cross between the threads' ranges pay
// this for their grains' data every step. On these machines it has measured 230-270 ns at some
// times and about 80 ns at others (the host moves the virtual CPUs), and the speed-up follows it.
// Prints each run's throughput in particle-steps per second, the medians and the ratios, the
// share of listed pairs that crossed between the two threads' ranges, the share of the two-thread
// run's steps done several to a parallel region, the neighbour builds' share of each run's wall
// time and how the builds and the rest scaled, and checks that both thread counts gave the same
// M(t). Last, the same comparison inside one run, the three kinds of run taken in turn in short
// segments (below), which the host's slow phases cannot favour.
//
//   bench_dem_threads [--grains 3000] [--D 12] [--silo-d 40] [--discharge-s 0.5] [--repeats 3]
//   [--order auto]
#include <fmt/format.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#ifdef __linux__
#include <sched.h>
#endif

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <string>
#include <thread>
#include <vector>

#include "sim/dem/silo.hpp"

using namespace siloflux::sim::dem;

namespace {
double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}
// The CPUs this process may run on (Linux), so that a one-thread run can be pinned to each.
std::vector<int> allowed_cpus() {
    std::vector<int> cpus;
#ifdef __linux__
    cpu_set_t set;
    CPU_ZERO(&set);
    if (sched_getaffinity(0, sizeof set, &set) == 0)
        for (int c = 0; c < CPU_SETSIZE; ++c)
            if (CPU_ISSET(c, &set)) cpus.push_back(c);
#endif
    return cpus;
}

// Pins the calling thread to `cpu`, or (cpu < 0) lets it run on all of `all` again.
bool pin(int cpu, const std::vector<int>& all) {
#ifdef __linux__
    cpu_set_t set;
    CPU_ZERO(&set);
    if (cpu >= 0)
        CPU_SET(cpu, &set);
    else
        for (int c : all) CPU_SET(c, &set);
    return sched_setaffinity(0, sizeof set, &set) == 0;
#else
    (void)cpu, (void)all;
    return false;
#endif
}

// The one-way time of a cache line between CPUs a and b, in ns: threads pinned to each pass a
// counter back and forth (each waits for the other's store). Negative if they cannot be pinned.
double handoff_ns(int a, int b, const std::vector<int>& all) {
    struct alignas(64) Line {
        std::atomic<long> v{0};
    } line;
    constexpr long n = 200000;
    bool ok_b = true;
    std::thread other([&] {
        ok_b = pin(b, all);
        for (long k = 1; k < n; k += 2) {
            while (line.v.load(std::memory_order_acquire) != k) {
            }
            line.v.store(k + 1, std::memory_order_release);
        }
    });
    const bool ok_a = pin(a, all);
    const auto t0 = std::chrono::steady_clock::now();
    for (long k = 0; k < n; k += 2) {
        while (line.v.load(std::memory_order_acquire) != k) {
        }
        line.v.store(k + 1, std::memory_order_release);
    }
    other.join();
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return ok_a && ok_b ? s / static_cast<double>(n) * 1e9 : -1.0;
}
}  // namespace

int main(int argc, char** argv) {
#ifndef _OPENMP
    fmt::print(stderr, "bench_dem_threads: built without OpenMP, nothing to compare\n");
    return 1;
#endif
    SiloConfig c;
    c.grains = 3000;
    c.D_m = 12e-3;
    c.silo_d_m = 40e-3;
    double discharge_s = 0.5;
    int repeats = 3;
    const char* usage =
        "usage: bench_dem_threads [--grains 3000] [--D 12] [--silo-d 40] [--discharge-s 0.5] "
        "[--repeats 3] [--order auto|z|x]\n"
        "  --order: the cell order of the spatial sort (auto: the smaller cut between the "
        "threads)\n";
    for (int i = 1; i < argc; i += 2) {
        std::string k = argv[i];
        if (k == "--help" || k == "-h") {
            fmt::print("{}", usage);
            return 0;
        }
        if (i + 1 >= argc) {
            fmt::print(stderr, "bench_dem_threads: {} needs a value\n{}", k, usage);
            return 2;
        }
        if (k == "--order") {
            const std::string o = argv[i + 1];
            if (o == "auto")
                c.sort_order = SiloConfig::SortOrder::automatic;
            else if (o == "z")
                c.sort_order = SiloConfig::SortOrder::z;
            else if (o == "x")
                c.sort_order = SiloConfig::SortOrder::x;
            else {
                fmt::print(stderr, "bench_dem_threads: --order takes auto, z or x, not '{}'\n", o);
                return 2;
            }
            continue;
        }
        char* end = nullptr;
        const double v = std::strtod(argv[i + 1], &end);
        if (end == argv[i + 1] || *end != '\0') {
            fmt::print(stderr, "bench_dem_threads: {} takes a number, not '{}'\n", k, argv[i + 1]);
            return 2;
        }
        if (k == "--grains")
            c.grains = static_cast<int>(v);
        else if (k == "--D")
            c.D_m = v * 1e-3;
        else if (k == "--silo-d")
            c.silo_d_m = v * 1e-3;
        else if (k == "--discharge-s")
            discharge_s = v;
        else if (k == "--repeats")
            repeats = static_cast<int>(v);
        else {
            fmt::print(stderr, "bench_dem_threads: unknown option {}\n{}", k, usage);
            return 2;
        }
    }
    if (repeats < 1 || c.grains < 1 || discharge_s <= 0) {
        fmt::print(stderr,
                   "bench_dem_threads: --repeats, --grains and --discharge-s must be positive\n");
        return 2;
    }
    c.threads = 2;
    c.min_grains_per_thread = 0;  // measure two threads even where siloflux would use one
    Silo filled(c);
    fmt::print("filling {} grains (d = {} mm, D = {} mm, silo {} mm) ...\n", c.grains, c.d_m * 1e3,
               c.D_m * 1e3, c.silo_d_m * 1e3);
    filled.fill();
    const std::vector<int> cpus = allowed_cpus();
    const bool pinned = cpus.size() >= 2;
    if (!pinned) fmt::print("fewer than two CPUs to pin to: the one-thread runs are not pinned\n");
    // Per repeat: run 0 one thread on cpus[0], run 1 one thread on cpus[1], run 2 two threads.
    std::vector<double> tp_a, tp_b, tp2, ratios, ratio_a, ratio_b, handoff;
    // The neighbour builds' share of each kind of run's wall time, and the speed-up of the builds
    // and of the rest (the same form as the whole run's: against the mean of the two CPUs' rates).
    std::vector<double> build_share1, build_share2, build_ratio, rest_ratio;
    bool same = true;
    double crossing = 0, in_regions = 0, whole_mass_out = 0;
    bool by_x = false;
    for (int r = 0; r < repeats; ++r) {
        if (pinned) {
            handoff.push_back(handoff_ns(cpus[0], cpus[1], cpus));
            fmt::print("repeat {} a cache line from CPU {} to CPU {}: {:.0f} ns\n", r + 1, cpus[0],
                       cpus[1], handoff.back());
        }
        double tp[3] = {0, 0, 0}, build_s[3] = {0, 0, 0}, wall_s[3] = {0, 0, 0};
        std::vector<Silo::Sample> out[3];
        for (int k = 0; k < 3; ++k) {
            const int run = (k + r) % 3;
            const int threads = run == 2 ? 2 : 1;
            if (pinned && !pin(run == 2 ? -1 : cpus[static_cast<std::size_t>(run)], cpus)) {
                fmt::print(stderr, "bench_dem_threads: could not set the CPU affinity\n");
                return 1;
            }
            Silo s = filled;
#ifdef _OPENMP
            omp_set_num_threads(threads);
#endif
            const long ps0 = s.particle_steps();
            auto t0 = std::chrono::steady_clock::now();
            out[run] = s.discharge(discharge_s, 100);
            double wall =
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
            tp[run] = static_cast<double>(s.particle_steps() - ps0) / wall;
            build_s[run] = s.neighbour_build_seconds() - filled.neighbour_build_seconds();
            wall_s[run] = wall;
            if (run == 2) {
                whole_mass_out =
                    s.mass_out_kg() -
                    filled.mass_out_kg();  // (M(t)'s last sample may be before the end)
                crossing = s.crossing_share(), by_x = s.sorted_by_x();
                in_regions = static_cast<double>(s.steps_in_regions() - filled.steps_in_regions()) /
                             static_cast<double>(std::max(1L, s.steps() - filled.steps()));
            }
            const std::string where =
                run == 2 ? "2 threads      "
                : pinned ? fmt::format("1 thread, CPU {}", cpus[static_cast<std::size_t>(run)])
                         : std::string("1 thread       ");
            fmt::print("repeat {} {}: {:.3f} M particle-steps/s ({:.2f} s, {} neighbour builds)\n",
                       r + 1, where, tp[run] / 1e6, wall,
                       s.neighbour_builds() - filled.neighbour_builds());
        }
        tp_a.push_back(tp[0]);
        tp_b.push_back(tp[1]);
        tp2.push_back(tp[2]);
        ratios.push_back(tp[2] / (0.5 * (tp[0] + tp[1])));
        ratio_a.push_back(tp[2] / tp[0]);
        ratio_b.push_back(tp[2] / tp[1]);
        auto against_mean = [](const double* t) {
            return (1 / t[2]) / (0.5 * (1 / t[0] + 1 / t[1]));
        };
        const double rest_s[3] = {wall_s[0] - build_s[0], wall_s[1] - build_s[1],
                                  wall_s[2] - build_s[2]};
        build_share1.push_back(0.5 * (build_s[0] / wall_s[0] + build_s[1] / wall_s[1]));
        build_share2.push_back(build_s[2] / wall_s[2]);
        build_ratio.push_back(against_mean(build_s));
        rest_ratio.push_back(against_mean(rest_s));
        for (int run = 0; run < 2; ++run)
            same = same && out[run].size() == out[2].size() &&
                   std::equal(
                       out[run].begin(), out[run].end(), out[2].begin(),
                       [](const auto& x, const auto& y) { return x.mass_out_kg == y.mass_out_kg; });
    }
    // The same comparison inside one run: a copy of the filled silo discharged for three times as
    // long, in segments of 0.04 s (about 1500 steps) taken in turn on one thread pinned to each CPU
    // and on two threads, the order rotating from one round to the next. The host's slow phases,
    // which last seconds to minutes on these machines, then fall on the three alike; runs made one
    // after another can differ by more than the speed-up's distance from its goal. What it costs
    // instead: at the start of each segment the lines that the other core holds move over (after a
    // two-thread segment, about half the silo's data: under a megabyte on the default deck, some
    // tenths of a millisecond against a segment's few tenths of a second). The run is the same run
    // on any thread count (tested), so its mass out is checked against the whole runs' too.
    double seg_time[3] = {0, 0, 0};
    long seg_ps[3] = {0, 0, 0}, segments = 0;
    bool same_interleaved = true;
    {
        Silo s = filled;
        s.set_open(true);
        const long total = 3 * static_cast<long>(std::llround(discharge_s / s.dt()));
        const long seg = std::max(1L, static_cast<long>(std::llround(0.04 / s.dt())));
        const long whole = total / 3;  // (the whole runs' steps: their M(t) ends there)
        const double m0 = s.mass_out_kg();
        for (long k = 0; k < total; ++segments) {
            const int mode = static_cast<int>((segments % 3 + segments / 3) %
                                              3);  // 0, 1: one thread on CPU 0, 1; 2: two
            if (pinned && !pin(mode == 2 ? -1 : cpus[static_cast<std::size_t>(mode)], cpus)) {
                fmt::print(stderr, "bench_dem_threads: could not set the CPU affinity\n");
                return 1;
            }
#ifdef _OPENMP
            omp_set_num_threads(mode == 2 ? 2 : 1);
#endif
            const long n = std::min(seg, (k < whole ? whole : total) - k);
            const long ps0 = s.particle_steps();
            const auto t0 = std::chrono::steady_clock::now();
            s.advance(n);
            seg_time[mode] +=
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
            seg_ps[mode] += s.particle_steps() - ps0;
            k += n;
            if (k == whole) same_interleaved = s.mass_out_kg() - m0 == whole_mass_out;
        }
    }
    const std::string a = pinned ? fmt::format("CPU {}", cpus[0]) : "run a";
    const std::string b = pinned ? fmt::format("CPU {}", cpus[1]) : "run b";
    fmt::print(
        "\none thread: {} {:.3f}, {} {:.3f}; two threads {:.3f} M particle-steps/s (medians)\n", a,
        median(tp_a) / 1e6, b, median(tp_b) / 1e6, median(tp2) / 1e6);
    fmt::print("speed-up against one thread on {}: {:.2f}, on {}: {:.2f}\n", a, median(ratio_a), b,
               median(ratio_b));
    fmt::print(
        "speed-up against the mean of the two one-thread runs: {:.2f} (median of {} repeats; goal "
        ">= 1.7)\n",
        median(ratios), ratios.size());
    fmt::print(
        "listed pairs crossing between the two threads' ranges: {:.1f} % (the cells sorted in "
        "order of {})\n",
        100 * crossing, by_x ? "x: a vertical cut" : "z: a horizontal cut");
    fmt::print(
        "steps of the two-thread run done several to a parallel region: {:.1f} % (the others end "
        "in an "
        "outflow or a neighbour build)\n",
        100 * in_regions);
    fmt::print(
        "neighbour builds: {:.1f} % of the one-thread runs' wall time, {:.1f} % of the two-thread "
        "run's; "
        "speed-up of the builds {:.2f}, of the rest {:.2f} (medians)\n",
        100 * median(build_share1), 100 * median(build_share2), median(build_ratio),
        median(rest_ratio));
    if (!handoff.empty())
        fmt::print("a cache line from CPU {} to CPU {}: {:.0f} ns (median)\n", cpus[0], cpus[1],
                   median(handoff));
    double seg_tp[3];
    for (int m = 0; m < 3; ++m) seg_tp[m] = static_cast<double>(seg_ps[m]) / seg_time[m];
    fmt::print(
        "interleaved in one run ({} segments of 0.04 s, the order rotating): one thread: {} "
        "{:.3f}, {} {:.3f}; "
        "two threads {:.3f} M particle-steps/s\n",
        segments, a, seg_tp[0] / 1e6, b, seg_tp[1] / 1e6, seg_tp[2] / 1e6);
    fmt::print(
        "speed-up, interleaved, against the mean of the two one-thread segments: {:.2f} (goal >= "
        "1.7)\n",
        seg_tp[2] / (0.5 * (seg_tp[0] + seg_tp[1])));
    same = same && same_interleaved;
    fmt::print(
        "M(t) identical with 1 and 2 threads, and the interleaved run's mass out after as many "
        "steps: {}\n",
        same ? "yes" : "NO");
    return same ? 0 : 1;
}
