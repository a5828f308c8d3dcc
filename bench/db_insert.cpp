// Sample append speed: siloflux's TrialWriter against a bare sqlite3 C-API insert loop on the
// same row shape, the same schema and the same pragmas, in one invocation, runs interleaved.
// Goal (database issue): at least 0.9x the bare loop. Both run at the recording's settings (WAL,
// synchronous=FULL: every commit fsynced, what makes a power cut lose at most the last commit
// interval, tests/test_power_cut.cpp) and at synchronous=NORMAL, for what FULL costs.
//
//   build/bin/bench_db_insert [rows=1000000] [repeats=3]
#include <fmt/format.h>
#include <sqlite3.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "db/database.hpp"
#include "db/trials.hpp"

using namespace siloflux;
namespace fs = std::filesystem;
using clk = std::chrono::steady_clock;

namespace {

std::string fresh(const std::string& dir, const std::string& name) {
    auto p = dir + "/" + name;
    for (const char* ext : {"", "-wal", "-shm"}) fs::remove(p + ext);
    return p;
}

// The bare loop: the siloflux schema (so the same table and index), then plain C API.
double bare_loop(const std::string& path, long rows, db::Durability durability) {
    { db::Database d(path, db::OpenMode::create, durability); }
    sqlite3* h = nullptr;
    sqlite3_open(path.c_str(), &h);
    sqlite3_exec(h,
                 durability == db::Durability::full
                     ? "PRAGMA journal_mode=WAL; PRAGMA synchronous=FULL;"
                     : "PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL;",
                 nullptr, nullptr, nullptr);
    sqlite3_exec(h,
                 "INSERT INTO trials (uid, created_utc, source, siloflux_version) VALUES ('b', "
                 "'now', 'import', 'x')",
                 nullptr, nullptr, nullptr);
    sqlite3_stmt* st = nullptr;
    sqlite3_prepare_v2(
        h,
        "INSERT INTO samples (trial_id, seq, t_s, wall_unix_s, value, unit, stable, raw) "
        "VALUES (?,?,?,?,?,?,?,?)",
        -1, &st, nullptr);
    const std::string unit = "g", raw = "     192.21 g";
    auto t0 = clk::now();
    auto last_commit = t0;
    sqlite3_exec(h, "BEGIN", nullptr, nullptr, nullptr);
    for (long i = 0; i < rows; ++i) {
        sqlite3_bind_int64(st, 1, 1);
        sqlite3_bind_int64(st, 2, i);
        sqlite3_bind_double(st, 3, 0.1 * static_cast<double>(i));
        sqlite3_bind_double(st, 4, 1.7e9 + 0.1 * static_cast<double>(i));
        sqlite3_bind_double(st, 5, 0.01 * static_cast<double>(i));
        sqlite3_bind_text(st, 6, unit.data(), static_cast<int>(unit.size()), SQLITE_STATIC);
        sqlite3_bind_int(st, 7, 1);
        sqlite3_bind_text(st, 8, raw.data(), static_cast<int>(raw.size()), SQLITE_STATIC);
        sqlite3_step(st);
        sqlite3_reset(st);
        // The same commit rule as the recorder: at least once per second.
        if (clk::now() - last_commit >= std::chrono::seconds(1)) {
            sqlite3_exec(h, "COMMIT; BEGIN", nullptr, nullptr, nullptr);
            last_commit = clk::now();
        }
    }
    sqlite3_exec(h, "COMMIT", nullptr, nullptr, nullptr);
    double s = std::chrono::duration<double>(clk::now() - t0).count();
    sqlite3_finalize(st);
    sqlite3_close(h);
    return static_cast<double>(rows) / s;
}

double trial_writer(const std::string& path, long rows, db::Durability durability) {
    db::Database d(path, db::OpenMode::create, durability);
    db::TrialStart start;
    start.source = db::TrialSource::import;
    db::TrialWriter w(d, start);
    db::SampleRow r;
    r.unit = "g";
    r.raw = "     192.21 g";
    auto t0 = clk::now();
    for (long i = 0; i < rows; ++i) {
        r.seq = i;
        r.t_s = 0.1 * static_cast<double>(i);
        r.wall_unix_s = 1.7e9 + r.t_s;
        r.value = 0.01 * static_cast<double>(i);
        w.add_sample(r);
    }
    w.finish({db::TrialStatus::complete, "", rows, 0});
    double s = std::chrono::duration<double>(clk::now() - t0).count();
    return static_cast<double>(rows) / s;
}

}  // namespace

int main(int argc, char** argv) {
    long rows = argc > 1 ? std::atol(argv[1]) : 1000000;
    int repeats = argc > 2 ? std::atoi(argv[2]) : 3;
    if (rows <= 0 || repeats <= 0) {
        fmt::print(stderr, "usage: bench_db_insert [rows > 0] [repeats > 0]\n");
        return 2;
    }
    char tmpl[] = "/tmp/siloflux-bench-XXXXXX";
    std::string dir = ::mkdtemp(tmpl);
    auto median = [](std::vector<double> v) {
        std::sort(v.begin(), v.end());
        return v[v.size() / 2];
    };
    std::vector<double> full_bare, full_ours, normal_bare, normal_ours;
    for (int k = 0; k < repeats; ++k) {  // interleaved: drift hits all alike
        for (auto durability : {db::Durability::full, db::Durability::normal}) {
            const bool full = durability == db::Durability::full;
            auto& bare = full ? full_bare : normal_bare;
            auto& ours = full ? full_ours : normal_ours;
            bare.push_back(bare_loop(fresh(dir, "bare.db"), rows, durability));
            ours.push_back(trial_writer(fresh(dir, "ours.db"), rows, durability));
            fmt::print(
                "run {} synchronous={}: bare sqlite3 {:.0f} rows/s, TrialWriter {:.0f} rows/s, "
                "ratio {:.3f}\n",
                k + 1, full ? "FULL" : "NORMAL", bare.back(), ours.back(),
                ours.back() / bare.back());
        }
    }
    const double fb = median(full_bare), fo = median(full_ours), nb = median(normal_bare),
                 no = median(normal_ours);
    fmt::print(
        "median of {} runs of {} rows, synchronous=FULL (the recording's): bare {:.0f} rows/s, "
        "TrialWriter {:.0f} rows/s, ratio {:.3f} (goal >= 0.9)\n",
        repeats, rows, fb, fo, fo / fb);
    fmt::print(
        "synchronous=NORMAL: bare {:.0f} rows/s, TrialWriter {:.0f} rows/s, ratio {:.3f}; FULL's "
        "cost to TrialWriter: {:.3f}x NORMAL's rate\n",
        nb, no, no / nb, fo / no);
    fs::remove_all(dir);
    return 0;
}
