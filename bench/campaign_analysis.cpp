// Campaign analysis speed: 1000 trials x 3000 samples read from the database, each trial's
// window and fit, the grouping, phi_ff and the law fits. Goal (analysis issue): under 2 s.
// The baseline printed beside it is the bare read of the same samples (SELECT of every row),
// so the ratio says how much the analysis adds to the I/O.
//
//   build/bin/bench_campaign [trials=1000] [samples=3000] [repeats=3]
#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <fmt/format.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <vector>

#include "pipeline/campaign_analysis.hpp"
#include "tests/synthetic_campaign.hpp"

using namespace siloflux;
using clk = std::chrono::steady_clock;

int main(int argc, char** argv) {
    int trials = argc > 1 ? std::atoi(argv[1]) : 1000;
    int samples = argc > 2 ? std::atoi(argv[2]) : 3000;
    int repeats = argc > 3 ? std::atoi(argv[3]) : 3;
    if (trials <= 0 || samples < 100 || repeats <= 0) {
        fmt::print(stderr, "usage: bench_campaign [trials > 0] [samples >= 100] [repeats > 0]\n");
        return 2;
    }
    char tmpl[] = "/tmp/siloflux-bench-XXXXXX";
    std::string dir = ::mkdtemp(tmpl);
    auto path = dir + "/campaign.db";
    {
        db::Database d(path, db::OpenMode::create, db::Durability::normal);
        test::SyntheticCampaign c;
        c.samples = samples;
        c.repeats = 1 + trials / 100;  // enough pairs of the paper's catalog to reach `trials`
        c.max_trials = trials;
        c.ratio_min = 3;
        c.ratio_max = 300;
        auto t0 = clk::now();
        int n = c.write(d);
        fmt::print("wrote {} trials x {} samples in {:.1f} s\n", n, samples,
                   std::chrono::duration<double>(clk::now() - t0).count());
    }
    std::vector<double> bare, full;
    for (int k = 0; k < repeats; ++k) {
        {
            db::Database d(path, db::OpenMode::existing);
            auto t0 = clk::now();
            SQLite::Statement q(
                d.sql(), "SELECT t_s, value, unit, stable FROM samples ORDER BY trial_id, seq");
            double sum = 0;
            while (q.executeStep()) sum += q.getColumn(0).getDouble() + q.getColumn(1).getDouble();
            bare.push_back(std::chrono::duration<double>(clk::now() - t0).count());
            if (sum == 42.0) fmt::print(" ");  // keep the loop
        }
        {
            db::Database d(path, db::OpenMode::existing);
            auto t0 = clk::now();
            auto run =
                pipeline::analyse_campaign_from_db(d, {}, {analysis::WindowConfig{}, false}, {});
            full.push_back(std::chrono::duration<double>(clk::now() - t0).count());
            fmt::print(
                "run {}: bare read {:.3f} s, campaign analysis {:.3f} s ({} groups, phi_ff {:.4f} "
                "{}), "
                "ratio {:.2f}\n",
                k + 1, bare.back(), full.back(), run.result.groups.size(), run.result.phi_ff.value,
                run.result.phi_ff.method, full.back() / bare.back());
        }
    }
    std::sort(bare.begin(), bare.end());
    std::sort(full.begin(), full.end());
    fmt::print(
        "median: bare read {:.3f} s, campaign analysis {:.3f} s (goal < 2 s), ratio {:.2f}\n",
        bare[bare.size() / 2], full[full.size() / 2],
        full[full.size() / 2] / bare[bare.size() / 2]);
    std::filesystem::remove_all(dir);
    return 0;
}
