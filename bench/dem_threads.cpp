// The mini-DEM's speed-up from one thread to two: one silo filled once, then the same discharge
// run from copies of it with 1 and with 2 threads, interleaved and alternating which goes first
// (these machines drift by tens of percent). Prints each run's throughput in particle-steps per
// second, the medians and their ratio, and checks that both thread counts gave the same M(t).
//
//   bench_dem_threads [--grains 3000] [--D 12] [--silo-d 40] [--discharge-s 0.5] [--repeats 3]
#include <fmt/format.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <string>
#include <vector>

#include "sim/dem/silo.hpp"

using namespace siloflux::sim::dem;

namespace {
double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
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
    for (int i = 1; i + 1 < argc; i += 2) {
        std::string k = argv[i];
        double v = std::atof(argv[i + 1]);
        if (k == "--grains") c.grains = static_cast<int>(v);
        else if (k == "--D") c.D_m = v * 1e-3;
        else if (k == "--silo-d") c.silo_d_m = v * 1e-3;
        else if (k == "--discharge-s") discharge_s = v;
        else if (k == "--repeats") repeats = static_cast<int>(v);
        else {
            fmt::print(stderr, "bench_dem_threads: unknown option {}\n", k);
            return 2;
        }
    }
    c.threads = 2;
    c.min_grains_per_thread = 0;  // measure two threads even where siloflux would use one
    Silo filled(c);
    fmt::print("filling {} grains (d = {} mm, D = {} mm, silo {} mm) ...\n", c.grains, c.d_m * 1e3, c.D_m * 1e3,
               c.silo_d_m * 1e3);
    filled.fill();
    std::vector<double> tp1, tp2, ratios;
    bool same = true;
    for (int r = 0; r < repeats; ++r) {
        double tp[3] = {0, 0, 0};
        std::vector<Silo::Sample> out[3];
        for (int k = 0; k < 2; ++k) {
            const int threads = (r % 2 == 0) == (k == 0) ? 1 : 2;
            Silo s = filled;
#ifdef _OPENMP
            omp_set_num_threads(threads);
#endif
            const long ps0 = s.particle_steps();
            auto t0 = std::chrono::steady_clock::now();
            out[threads] = s.discharge(discharge_s, 100);
            double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
            tp[threads] = static_cast<double>(s.particle_steps() - ps0) / wall;
            fmt::print("repeat {} threads {}: {:.3f} M particle-steps/s ({:.2f} s, {} neighbour builds)\n", r + 1,
                       threads, tp[threads] / 1e6, wall, s.neighbour_builds() - filled.neighbour_builds());
        }
        tp1.push_back(tp[1]);
        tp2.push_back(tp[2]);
        ratios.push_back(tp[2] / tp[1]);
        same = same && out[1].size() == out[2].size() &&
               std::equal(out[1].begin(), out[1].end(), out[2].begin(),
                          [](const auto& a, const auto& b) { return a.mass_out_kg == b.mass_out_kg; });
    }
    fmt::print("\n1 thread {:.3f}, 2 threads {:.3f} M particle-steps/s (medians); speed-up {:.2f} (median of {} "
               "pairs; goal >= 1.7)\n",
               median(tp1) / 1e6, median(tp2) / 1e6, median(ratios), ratios.size());
    fmt::print("M(t) identical with 1 and 2 threads: {}\n", same ? "yes" : "NO");
    return same ? 0 : 1;
}
