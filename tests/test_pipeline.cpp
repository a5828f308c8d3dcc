// The acquisition pipeline in-process: the same driver, recorder and database over a
// pseudo-terminal in real time and over a memory stream on a simulated clock.
#include <catch2/catch.hpp>

#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>

#include <cmath>
#include <filesystem>
#include <vector>

#include "apps/acquisition.hpp"
#include "db/database.hpp"
#include "sim/analytic_discharge.hpp"

using namespace siloflux;
namespace fs = std::filesystem;

namespace {

struct Row {
    std::int64_t seq;
    double t_s;
    double value;
    std::string unit, raw;
    bool stable;
};

std::vector<Row> rows(const std::string& db, std::int64_t trial) {
    SQLite::Database d(db, SQLite::OPEN_READONLY);
    SQLite::Statement q(d, "SELECT seq, t_s, value, unit, stable, raw FROM samples WHERE trial_id = ? ORDER BY seq");
    q.bind(1, trial);
    std::vector<Row> out;
    while (q.executeStep())
        out.push_back({q.getColumn(0).getInt64(), q.getColumn(1).getDouble(), q.getColumn(2).getDouble(),
                       q.getColumn(3).getString(), q.getColumn(5).getString(), q.getColumn(4).getInt() != 0});
    return out;
}

// A discharge that starts 1 s into the recording: the lines change from slot to slot, so a value
// taken at the wrong time shows.
daq::SimulatedBalance make_balance() {
    sim::AnalyticDischarge model{250.0, 1.0, 0.2, 3000.0, 0.0};
    daq::SimulatedBalanceConfig c;
    c.seed = 42;
    c.noise_g = 0.02;
    return daq::SimulatedBalance([model](double t) { return model.mass_g(t); }, c);
}

app::AcquireOptions options(const std::string& db) {
    app::AcquireOptions o;
    o.db_path = db;
    o.duration_s = 4.0;  // ends between two slots (3.95 and 4.05 s): both paths keep the same count
    o.interactive = false;
    o.live_line = false;
    o.start.source = "simulation";
    return o;
}

}  // namespace

TEST_CASE("memory and pty paths store the same lines, memory times are exact, pty times within 20 ms") {
    auto dir = fs::temp_directory_path() / fs::path("siloflux-pipeline-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    const std::string db = (dir / "t.db").string();
    std::atomic<bool> no{false};

    auto b1 = make_balance();
    auto m1 = app::acquire_from_memory(b1, options(db), no);
    auto b2 = make_balance();
    auto m2 = app::acquire_from_memory(b2, options(db), no);
    auto b3 = make_balance();
    auto p = app::acquire_from_simulated(b3, options(db), no);
    REQUIRE(m1.status == "complete");
    REQUIRE(m2.status == "complete");
    REQUIRE(p.status == "complete");

    auto a = rows(db, m1.trial_id), b = rows(db, m2.trial_id), c = rows(db, p.trial_id);
    // 4 s at 10 Hz: the display's slots 0.05, 0.15, ..., 3.95 s (half a period after CP).
    REQUIRE(a.size() == 40);
    REQUIRE(b.size() == a.size());
    REQUIRE(c.size() == a.size());
    double worst_pty = 0;
    for (std::size_t i = 0; i < a.size(); ++i) {
        INFO("sample " << i << ": " << a[i].raw << " / " << c[i].raw);
        // Two memory runs: bit for bit, times included.
        CHECK(a[i].seq == b[i].seq);
        CHECK(a[i].t_s == b[i].t_s);
        CHECK(a[i].raw == b[i].raw);
        // The simulated clock stamps each line at its display slot, (k + 1/2) / 10 Hz, to the
        // clock's nanosecond (the slot is rounded up to it).
        CHECK(a[i].t_s == Approx(0.1 * (static_cast<double>(i) + 0.5)).margin(2e-9));
        // The pty path: the same lines, received in real time.
        CHECK(c[i].seq == a[i].seq);
        CHECK(c[i].value == a[i].value);
        CHECK(c[i].unit == a[i].unit);
        CHECK(c[i].stable == a[i].stable);
        CHECK(c[i].raw == a[i].raw);
        worst_pty = std::max(worst_pty, std::abs(c[i].t_s - a[i].t_s));
    }
    INFO("largest pty - memory time difference " << worst_pty << " s");
    CHECK(worst_pty <= 0.020);
    // The flow is in the lines (not a flat reading that would match trivially).
    CHECK(a.back().value - a.front().value == Approx(250.0 * 2.8).margin(60.0));
    fs::remove_all(dir);
}
