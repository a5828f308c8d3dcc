// Power cuts survived: an acquisition through the memory transport into a database on a VFS
// that cuts the power at a chosen write (tests/power_cut_vfs.hpp), at 200 writes spread over the
// recording, each in a child process that dies at the cut as a machine does. After each, the
// database is opened again with the real VFS and must be whole: integrity_check ok, the trial
// there and interrupted, every stored sample one the balance sent, in order, and no sample lost
// that arrived more than a commit interval (and one commit's time) before the cut.
#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <sys/wait.h>
#include <unistd.h>
#include <catch2/catch.hpp>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>

#include "daq/memory_stream.hpp"
#include "daq/simulated_balance.hpp"
#include "db/database.hpp"
#include "pipeline/acquisition.hpp"
#include "power_cut_vfs.hpp"
#include "sim/analytic_discharge.hpp"

using namespace siloflux;
namespace fs = std::filesystem;
using steady = std::chrono::steady_clock;

namespace {

// The commit interval of these runs. The memory transport runs a trial as fast as the machine
// allows (2000 samples, 200 s of balance time, in 40 ms here), so the bench's 1 s would leave
// one commit in the whole run. The readings are slowed to 0.1 ms each and commits come every
// 5 ms: tens of commits to cut between. The bound checked is the bench's rule: no sample lost
// that reached the recorder more than a commit interval and one commit's time before the cut.
constexpr std::chrono::milliseconds commit_interval{5};
// One commit's time, at most (a WAL append and its fsync; under the sanitizers too).
constexpr double commit_time_ms = 250.0;
constexpr double trial_s = 200.0;  // 2000 samples at 10 Hz

struct Run {
    std::vector<std::string> sent;      // every intact reading line the balance sent
    std::vector<std::int64_t> seen_ns;  // when the balance made each reading (steady clock)
    std::uint64_t writes_at_first_reading = 0;
    pipeline::AcquireResult result;
};

// Records one trial into `db`. `on_reading` runs for every reading the balance makes, on the
// thread that reads the port.
Run record(const std::string& db, std::mutex& seen_mutex, std::vector<std::int64_t>& seen) {
    sim::AnalyticDischarge model{250.0, 20.0, 0.2, 6000.0, 0.0};  // opens at 20 s, drains at ~44 s
    daq::SimulatedBalanceConfig c;
    c.seed = 5;
    c.log_good_lines = true;
    Run run;
    int calls = 0;
    daq::SimulatedBalance balance(
        [&](double t) {
            if (++calls == 1) return model.mass_g(t);  // the balance's power-up, not a reading
            if (calls == 2) run.writes_at_first_reading = test::power_cut::writes();
            // 0.1 ms a reading: the 2000 readings take 0.2 s or more, tens of commits.
            std::this_thread::sleep_for(std::chrono::microseconds(100));
            std::lock_guard lock(seen_mutex);
            seen.push_back(steady::now().time_since_epoch().count());
            return model.mass_g(t);
        },
        c);
    daq::MemoryBalanceStream stream(balance);
    pipeline::AcquireOptions o;
    o.db_path = db;
    o.duration_s = trial_s;
    o.interactive = false;
    o.live_line = false;
    o.commit_interval = commit_interval;
    o.start.source = db::TrialSource::simulation;
    std::atomic<bool> no{false};
    run.result = pipeline::record_from(stream, o, no);
    run.sent = balance.good_lines();
    return run;
}

void remove_db(const std::string& db) {
    for (const char* ext : {"", "-wal", "-shm", "-journal"}) fs::remove(db + ext);
    for (const auto& e : fs::directory_iterator(fs::path(db).parent_path()))
        if (e.path().filename().string().find(".reserve-") != std::string::npos)
            fs::remove(e.path());
}

}  // namespace

TEST_CASE(
    "a power cut at any of 200 writes: the database whole, the trial interrupted, the lost "
    "samples only the last commit's") {
    const auto dir = fs::temp_directory_path() / ("siloflux-power-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    const std::string db = (dir / "cut.db").string();

    // The run uncut, through the shim (which only counts): what every cut run sends, and how
    // many writes a recording makes.
    test::power_cut::install({});
    std::mutex seen_mutex;
    std::vector<std::int64_t> seen;
    const Run reference = record(db, seen_mutex, seen);
    const std::uint64_t total_writes = test::power_cut::writes();
    REQUIRE(reference.result.status == db::TrialStatus::complete);
    const auto samples = static_cast<std::size_t>(reference.result.samples);
    REQUIRE(samples == reference.sent.size());
    // Each reading the balance makes is one sample (none before the stream starts).
    REQUIRE(seen.size() == samples);
    const std::uint64_t first_write = reference.writes_at_first_reading + 1;
    REQUIRE(total_writes > first_write + 200);
    INFO("the uncut recording: " << samples << " samples, " << total_writes << " writes, the first "
                                 << "reading at write " << first_write - 1);
    remove_db(db);

    const std::string report = (dir / "report").string();
    double worst_loss_ms = 0, worst_loss_samples = 0;
    int cuts = 0, interrupted = 0, complete = 0, reruns = 0;
    const int points = 200;
    for (int k = 0; k < points; ++k) {
        // Spread over the uncut run's writes. A run's count varies with how its rows fall into
        // commits (1089 to 1099 here, more under the sanitizers): a run that ends before its cut
        // (exit 3) is run again with the cut a quarter nearer the first reading.
        auto at = first_write + (total_writes - first_write) * static_cast<std::uint64_t>(k) /
                                    static_cast<std::uint64_t>(points);
        const auto mode = static_cast<test::power_cut::Mode>(k % 3);
        int status = 0;
        for (int attempt = 0; attempt < 6; ++attempt) {
            if (attempt > 0) {
                remove_db(db);
                at = first_write + (at - first_write) * 3 / 4;
            }
            const pid_t child = ::fork();
            REQUIRE(child >= 0);
            if (child == 0) {
                std::mutex m;
                std::vector<std::int64_t> child_seen;
                test::power_cut::Plan plan;
                plan.cut_at_write = at;
                plan.mode = mode;
                plan.seed = static_cast<std::uint64_t>(k) + 1;
                plan.on_cut = [&] {
                    const auto now = steady::now().time_since_epoch().count();
                    std::ofstream out(report, std::ios::trunc);
                    out << now << '\n';
                    std::lock_guard lock(m);
                    for (auto t : child_seen) out << t << '\n';
                    out.flush();
                    ::_exit(0);  // the power is gone: nothing else runs
                };
                test::power_cut::install(plan);
                try {
                    (void)record(db, m, child_seen);
                } catch (...) {
                    ::_exit(4);
                }
                ::_exit(3);  // the cut never came
            }
            REQUIRE(::waitpid(child, &status, 0) == child);
            REQUIRE(WIFEXITED(status));
            if (WEXITSTATUS(status) != 3) break;
            ++reruns;
        }
        INFO("cut " << k << " at write " << at << " (" << test::power_cut::to_string(mode) << ")");
        REQUIRE(WEXITSTATUS(status) == 0);
        ++cuts;

        std::vector<std::int64_t> child_seen;
        std::int64_t cut_ns = 0;
        {
            std::ifstream in(report);
            REQUIRE(in >> cut_ns);
            for (std::int64_t t; in >> t;) child_seen.push_back(t);
        }

        // Reopened with the real VFS (the shim counts only, with no cut planned, in this
        // process), the way the next command opens it: for writing, which recovers the trial.
        test::power_cut::install({});
        {
            SQLite::Database raw(db, SQLite::OPEN_READONLY);
            CHECK(raw.execAndGet("PRAGMA integrity_check").getString() == "ok");
        }
        db::Database d(db, db::OpenMode::existing);
        SQLite::Statement trial(d.sql(),
                                "SELECT t.id, s.status FROM trials t LEFT JOIN trial_stops s ON "
                                "s.trial_id = t.id");
        REQUIRE(trial.executeStep());
        const std::string st = trial.getColumn(1).getString();
        SQLite::Statement q(d.sql(), "SELECT raw, t_s FROM samples ORDER BY seq");
        std::size_t stored = 0;
        double last_t = -1;
        bool in_order = true, sent_ones = true;
        while (q.executeStep()) {
            if (stored >= reference.sent.size() ||
                q.getColumn(0).getString() != reference.sent[stored])
                sent_ones = false;
            if (!(q.getColumn(1).getDouble() > last_t)) in_order = false;
            last_t = q.getColumn(1).getDouble();
            ++stored;
        }
        CHECK(sent_ones);  // each stored sample is the line sent at its place: none invented
        CHECK(in_order);
        if (st == "complete") {  // the cut came after the trial's stop was on the disk
            ++complete;
            CHECK(stored == samples);
        } else {
            ++interrupted;
            CHECK(st == "interrupted");
        }
        // Lost: the readings made before the cut that are not stored. The first of them must
        // have come at most a commit interval and one commit's time before the cut.
        REQUIRE(stored <= child_seen.size());
        if (stored < child_seen.size()) {
            const double loss_ms = static_cast<double>(cut_ns - child_seen[stored]) / 1e6;
            worst_loss_ms = std::max(worst_loss_ms, loss_ms);
            worst_loss_samples =
                std::max(worst_loss_samples, static_cast<double>(child_seen.size() - stored));
            CHECK(loss_ms <= static_cast<double>(commit_interval.count()) + commit_time_ms);
        }
        remove_db(db);
    }
    WARN(cuts << " cuts, " << reruns << " run again with an earlier cut (" << interrupted
              << " trials interrupted, " << complete
              << " complete: cut after their stop was on disk); the most lost: "
              << worst_loss_samples << " samples, the first of them made " << worst_loss_ms
              << " ms before the cut (commit interval " << commit_interval.count() << " ms)");
    CHECK(cuts == points);
    CHECK(interrupted > points / 2);
    fs::remove_all(dir);
}
