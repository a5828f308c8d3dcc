// The acquisition pipeline in-process: the same driver, recorder and database over a
// pseudo-terminal in real time and over a memory stream on a simulated clock.
#include <catch2/catch.hpp>

#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <fmt/format.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <filesystem>
#include <optional>
#include <vector>

#include "daq/memory_stream.hpp"
#include "db/analyses.hpp"
#include "db/database.hpp"
#include "db/pictures.hpp"
#include "db/trials.hpp"
#include "pipeline/acquisition.hpp"
#include "pipeline/simulation.hpp"
#include "pipeline/trial_analysis.hpp"
#include "png_head.hpp"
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
    SQLite::Statement q(
        d,
        "SELECT seq, t_s, value, unit, stable, raw FROM samples WHERE trial_id = ? ORDER BY seq");
    q.bind(1, trial);
    std::vector<Row> out;
    while (q.executeStep())
        out.push_back({q.getColumn(0).getInt64(), q.getColumn(1).getDouble(),
                       q.getColumn(2).getDouble(), q.getColumn(3).getString(),
                       q.getColumn(5).getString(), q.getColumn(4).getInt() != 0});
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

pipeline::AcquireOptions options(const std::string& db) {
    pipeline::AcquireOptions o;
    o.db_path = db;
    o.duration_s = 4.0;  // ends between two slots (3.95 and 4.05 s): both paths keep the same count
    o.interactive = false;
    o.live_line = false;
    o.start.source = db::TrialSource::simulation;
    return o;
}

}  // namespace

TEST_CASE(
    "memory and pty paths store the same lines, memory times are exact, pty times within 20 ms") {
    auto dir =
        fs::temp_directory_path() / fs::path("siloflux-pipeline-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    const std::string db = (dir / "t.db").string();
    std::atomic<bool> no{false};

    auto b1 = make_balance();
    auto m1 = pipeline::acquire_from_memory(b1, options(db), no);
    auto b2 = make_balance();
    auto m2 = pipeline::acquire_from_memory(b2, options(db), no);
    auto b3 = make_balance();
    auto p = pipeline::acquire_from_simulated(b3, options(db), no);
    REQUIRE(m1.status == db::TrialStatus::complete);
    REQUIRE(m2.status == db::TrialStatus::complete);
    REQUIRE(p.status == db::TrialStatus::complete);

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

namespace {

struct FaultRun {
    pipeline::AcquireResult r;
    std::uint64_t good_sent = 0, junk_sent = 0, underloads_sent = 0, es_sent = 0, unheard = 0;
    std::int64_t stored = 0;
};

// One trial from a faulty simulated balance through the memory stream: deterministic, so every
// good line the balance sent can be counted against the samples stored.
FaultRun record_with(const std::string& db, daq::LineFaults faults, std::size_t max_read = 0,
                     double duration = 12.0, std::vector<std::pair<double, double>> unplugs = {},
                     double capacity_g = 6200) {
    sim::AnalyticDischarge model{250.0, 1.0, 0.2, 5000.0, 0.0};
    daq::SimulatedBalanceConfig c;
    c.seed = 3;
    c.capacity_g = capacity_g;
    c.faults = faults;
    daq::SimulatedBalance balance([model](double t) { return model.mass_g(t); }, c);
    daq::MemoryBalanceStream stream(balance);
    if (max_read) stream.set_max_read(max_read);
    auto o = options(db);
    o.duration_s = duration;
    std::atomic<bool> no{false};
    FaultRun f;
    pipeline::Reopen reopen;
    if (!unplugs.empty()) {
        stream.set_unplugs(std::move(unplugs));
        reopen = [&stream] { return stream.replug(); };
    }
    f.r = pipeline::record_from(stream, o, no, reopen);
    f.good_sent = balance.good_lines_sent();
    f.unheard = stream.good_lines_unheard();
    f.junk_sent = balance.junk_bursts_sent();
    f.underloads_sent = balance.underload_lines_sent();
    f.es_sent = balance.es_lines_sent();
    SQLite::Database d(db, SQLite::OPEN_READONLY);
    SQLite::Statement q(d, "SELECT count(*) FROM samples WHERE trial_id = ?");
    q.bind(1, f.r.trial_id);
    q.executeStep();
    f.stored = q.getColumn(0).getInt64();
    return f;
}

}  // namespace

TEST_CASE(
    "line faults: every good line the balance sent is a sample, the rest counted as bad lines") {
    auto dir =
        fs::temp_directory_path() / fs::path("siloflux-faults-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    const std::string db = (dir / "f.db").string();

    SECTION("line noise between the lines, and lines split across reads of 5 bytes") {
        daq::LineFaults lf;
        lf.junk_probability = 0.3;
        auto f = record_with(db, lf, 5);
        REQUIRE(f.r.status == db::TrialStatus::complete);
        CHECK(f.good_sent > 100);
        CHECK(static_cast<std::uint64_t>(f.stored) == f.good_sent);
        CHECK(f.junk_sent > 10);
        // Each burst is one bad line, unless it was all NUL bytes (dropped as an empty line).
        CHECK(f.r.bad_lines >= 1);
        CHECK(static_cast<std::uint64_t>(f.r.bad_lines) <= f.junk_sent);
    }
    SECTION("CR-only line endings") {
        daq::LineFaults lf;
        lf.cr_only = true;
        auto f = record_with(db, lf);
        REQUIRE(f.r.status == db::TrialStatus::complete);
        CHECK(static_cast<std::uint64_t>(f.stored) == f.good_sent);
        CHECK(f.r.bad_lines == 0);
    }
    SECTION("a stall: the balance prints nothing for 2 s") {
        daq::LineFaults lf;
        lf.stalls = {{3.0, 2.0}};
        auto f = record_with(db, lf);
        REQUIRE(f.r.status == db::TrialStatus::complete);
        CHECK(static_cast<std::uint64_t>(f.stored) == f.good_sent);
        CHECK(f.stored == 120 - 20);  // 12 s at 10 Hz less the 2 s stall
    }
    SECTION(
        "the pan lifted off for 1.5 s (underload lines) and the balance busy for 1 s (ES lines)") {
        daq::LineFaults lf;
        lf.pan_off = {{3.0, 1.5}};
        lf.busy = {{6.0, 1.0}};
        auto f = record_with(db, lf);
        const auto& r = f.r;
        REQUIRE(r.status == db::TrialStatus::complete);
        // 12 s at 10 Hz: 15 underload lines and 10 ES lines instead of readings.
        CHECK(f.underloads_sent == 15);
        CHECK(f.es_sent == 10);
        CHECK(static_cast<std::uint64_t>(f.stored) == f.good_sent);
        CHECK(f.good_sent == 120 - 15 - 10);
        db::Database d(db, db::OpenMode::existing);
        auto count = [&](const char* sql) {
            SQLite::Statement q(d.sql(), sql);
            q.bind(1, r.trial_id);
            q.executeStep();
            return static_cast<std::uint64_t>(q.getColumn(0).getInt64());
        };
        // Each underload line is kept raw as one, an event where they start and one where the
        // readings come back; never a sample, never a bad line. Each ES kept raw as an error.
        CHECK(r.bad_lines == 0);
        CHECK(static_cast<std::uint64_t>(r.underload_lines) == f.underloads_sent);
        CHECK(count("SELECT count(*) FROM raw_lines WHERE trial_id = ? AND kind = 'underload' AND "
                    "raw LIKE '-UL-%'") == 15);
        CHECK(count("SELECT count(*) FROM events WHERE trial_id = ? AND kind = 'underload' AND "
                    "abs(t_s - 3.05) < 0.06") == 1);
        CHECK(count("SELECT count(*) FROM events WHERE trial_id = ? AND kind = 'underload_ended' "
                    "AND abs(t_s - 4.55) < 0.06 AND note LIKE '%15 lines%'") == 1);
        CHECK(count("SELECT count(*) FROM raw_lines WHERE trial_id = ? AND kind = 'error' AND raw "
                    "LIKE 'ES%'") >= 10);
        // The analysis fits across the holes: the model's 250 g/s within 0.5 %.
        auto an = pipeline::analyse_trial(d, std::to_string(r.trial_id), {});
        REQUIRE(an.flux.ok);
        CHECK(an.flux.Q_kg_s == Approx(0.250).epsilon(0.005));
        CHECK(std::count(an.flux.flags.begin(), an.flux.flags.end(), "underload") == 1);
        CHECK_THAT(an.flux.message, Catch::Contains("under its zero range (the pan lifted?) from "
                                                    "t = 3.0 s"));
    }
    SECTION("a fill past the balance's capacity: overload lines, an event, no invented reading") {
        // 250 g/s from 1 s onto a 1500 g balance: over its capacity from 7 s to the end, 12 s.
        auto f = record_with(db, {}, 0, 12.0, {}, 1500.0);
        const auto& r = f.r;
        REQUIRE(r.status == db::TrialStatus::complete);
        CHECK(r.bad_lines == 0);
        // About 7 s to 12 s at 10 Hz (the model's fall and the balance's filter shift the
        // start): every line of the 12 s is a reading or an overload line.
        CHECK(r.overload_lines >= 45);
        CHECK(r.overload_lines <= 50);
        CHECK(static_cast<std::uint64_t>(r.overload_lines) + f.good_sent == 120);
        CHECK(static_cast<std::uint64_t>(f.stored) == f.good_sent);
        db::Database d(db, db::OpenMode::existing);
        auto count = [&](const char* sql) {
            SQLite::Statement q(d.sql(), sql);
            q.bind(1, r.trial_id);
            q.executeStep();
            return q.getColumn(0).getInt64();
        };
        // No reading above the capacity, none stored after the overload began.
        CHECK(count("SELECT count(*) FROM samples WHERE trial_id = ? AND value > 1500") == 0);
        CHECK(count("SELECT count(*) FROM events WHERE trial_id = ? AND kind = 'overload'") == 1);
        CHECK(count("SELECT count(*) FROM samples s JOIN events e ON e.trial_id = s.trial_id "
                    "WHERE s.trial_id = ? AND e.kind = 'overload' AND s.t_s > e.t_s") == 0);
        CHECK(count("SELECT count(*) FROM raw_lines WHERE trial_id = ? AND kind = 'overload'") ==
              r.overload_lines);
        // The analysis fits the readings there are (250 g/s within 0.5 %), and says why the
        // record stops.
        auto an = pipeline::analyse_trial(d, std::to_string(r.trial_id), {});
        REQUIRE(an.flux.ok);
        CHECK(an.flux.Q_kg_s == Approx(0.250).epsilon(0.005));
        CHECK(std::count(an.flux.flags.begin(), an.flux.flags.end(), "overload") == 1);
        CHECK_THAT(an.flux.message, Catch::Contains("over its capacity from t = 7."));
    }
    SECTION(
        "the Tare key pressed mid-flow: an event, the stored readings as they came, Q stitched") {
        // 250 g/s from 1 s; the Tare key at 6 s, in the middle of the 0.5-2 kg window (3 to 9 s).
        daq::LineFaults faults;
        faults.tares = {6.0};
        auto f = record_with(db, faults, 0, 12.0);
        const auto& r = f.r;
        REQUIRE(r.status == db::TrialStatus::complete);
        CHECK(static_cast<std::uint64_t>(f.stored) == f.good_sent);
        db::Database d(db, db::OpenMode::existing);
        auto count = [&](const char* sql) {
            SQLite::Statement q(d.sql(), sql);
            q.bind(1, r.trial_id);
            q.executeStep();
            return q.getColumn(0).getInt64();
        };
        // One event, at the slot of the key (6.05 s: the display's slot after it), its fall named.
        CHECK(count("SELECT count(*) FROM events WHERE trial_id = ? AND kind = 'tare_step'") == 1);
        CHECK(count("SELECT count(*) FROM events WHERE trial_id = ? AND kind = 'tare_step' AND "
                    "abs(t_s - 6.05) < 0.06 AND note LIKE '%fell from 12__.__ g to%'") == 1);
        // The samples are what the balance printed: after the key, the net reading from zero.
        CHECK(count("SELECT count(*) FROM samples WHERE trial_id = ? AND t_s > 6.1 AND t_s < 6.3 "
                    "AND value < 100") >= 1);
        auto an = pipeline::analyse_trial(d, std::to_string(r.trial_id), {});
        REQUIRE(an.flux.ok);
        REQUIRE(an.tares.size() == 1);
        CHECK(an.tares[0].t_s == Approx(6.05).margin(0.06));
        // The load the key took off, about 250 g/s for 5 s (the balance's filter lags it).
        CHECK(an.tares[0].offset * 1000 == Approx(1250).margin(60));
        // Stitched, the fit sees one discharge: the model's 250 g/s within 0.5 % (as without a
        // tare in the sections above).
        CHECK(an.flux.Q_kg_s == Approx(0.250).epsilon(0.005));
        CHECK(std::count(an.flux.flags.begin(), an.flux.flags.end(), "tare_stitched") == 1);
        CHECK_THAT(an.flux.message, Catch::Contains("t = 6.0 s, which no flow does") ||
                                        Catch::Contains("t = 6.1 s, which no flow does"));
        CHECK(an.json()["tare_steps"].size() == 1);
    }
    SECTION("no tare: no tare_step event and nothing stitched, across the opening") {
        auto f = record_with(db, {}, 0, 12.0);
        REQUIRE(f.r.status == db::TrialStatus::complete);
        db::Database d(db, db::OpenMode::existing);
        SQLite::Statement q(
            d.sql(), "SELECT count(*) FROM events WHERE trial_id = ? AND kind = 'tare_step'");
        q.bind(1, f.r.trial_id);
        q.executeStep();
        CHECK(q.getColumn(0).getInt64() == 0);
        auto an = pipeline::analyse_trial(d, std::to_string(f.r.trial_id), {});
        CHECK(an.tares.empty());
        CHECK(std::count(an.flux.flags.begin(), an.flux.flags.end(), "tare_stitched") == 0);
    }
    SECTION("the device unplugged twice: every line sent to a connected port is a sample") {
        // Pulled at 3 s for 2 s and at 7.05 s (mid-slot) for 0.5 s. The recorder notices (the
        // read fails), opens the device again with backoff (0.25, 0.5, 1 s ...), sets the
        // balance up again and goes on. What the balance printed while unplugged went nowhere.
        auto f = record_with(db, {}, 0, 12.0, {{3.0, 2.0}, {7.05, 0.5}});
        {  // Overlapping or empty unplugs are refused.
            daq::SimulatedBalance b([](double) { return 0.0; }, {});
            daq::MemoryBalanceStream m(b);
            CHECK_THROWS_AS(m.set_unplugs({{3.0, 2.0}, {4.0, 1.0}}), std::invalid_argument);
            CHECK_THROWS_AS(m.set_unplugs({{3.0, 0.0}}), std::invalid_argument);
        }
        const auto& r = f.r;
        REQUIRE(r.status == db::TrialStatus::complete);
        CHECK(r.gaps == 2);
        CHECK(f.unheard > 0);
        CHECK(static_cast<std::uint64_t>(f.stored) == f.good_sent - f.unheard);
        db::Database d(db, db::OpenMode::existing);
        SQLite::Statement ev(d.sql(),
                             "SELECT kind, t_s FROM events WHERE trial_id = ? AND kind IN "
                             "('disconnected', 'reconnected') ORDER BY t_s");
        ev.bind(1, r.trial_id);
        std::vector<std::pair<std::string, double>> events;
        while (ev.executeStep())
            events.emplace_back(ev.getColumn(0).getString(), ev.getColumn(1).getDouble());
        REQUIRE(events.size() == 4);
        CHECK(events[0].first == "disconnected");
        CHECK(events[1].first == "reconnected");
        CHECK(events[2].first == "disconnected");
        CHECK(events[3].first == "reconnected");
        // The simulated clock is exact: each pull is noticed within the 100 ms read it falls in
        // (event times count from the end of the first set-up, about 1 s of the balance's
        // time), and each gap ends after its outage plus at most one backoff step (1 s) and the
        // set-up (about 1.2 s of simulated exchanges).
        CHECK(events[0].second > 3.0 - 1.5);
        CHECK(events[0].second < 3.0);
        CHECK(events[2].second - events[0].second == Approx(7.05 - 3.0).margin(0.1));
        CHECK(events[1].second - events[0].second >= 2.0);
        CHECK(events[1].second - events[0].second <= 2.0 + 1.0 + 1.5);
        CHECK(events[3].second - events[2].second >= 0.5);
        CHECK(events[3].second - events[2].second <= 0.5 + 1.0 + 1.5);
        // Samples: seq without holes, times increasing.
        SQLite::Statement q(d.sql(),
                            "SELECT seq, t_s FROM samples WHERE trial_id = ? ORDER BY seq");
        q.bind(1, r.trial_id);
        std::int64_t expect = 0;
        double last = -1;
        while (q.executeStep()) {
            CHECK(q.getColumn(0).getInt64() == expect++);
            CHECK(q.getColumn(1).getDouble() > last);
            last = q.getColumn(1).getDouble();
        }
        auto an = pipeline::analyse_trial(d, std::to_string(r.trial_id), {});
        REQUIRE(an.flux.ok);
        CHECK(an.flux.Q_kg_s == Approx(0.250).epsilon(0.005));
    }
    SECTION("the unit switched to kg, then mg: events, units kept, Q in grams") {
        daq::LineFaults lf;
        lf.unit_switches = {{4.0, "kg"}, {6.0, "mg"}};
        auto f = record_with(db, lf);
        REQUIRE(f.r.status == db::TrialStatus::complete);
        CHECK(static_cast<std::uint64_t>(f.stored) == f.good_sent);
        db::Database d(db, db::OpenMode::existing);
        SQLite::Statement ev(
            d.sql(),
            "SELECT note FROM events WHERE trial_id = ? AND kind = 'unit_change' ORDER BY t_s");
        ev.bind(1, f.r.trial_id);
        std::vector<std::string> notes;
        while (ev.executeStep()) notes.push_back(ev.getColumn(0).getString());
        CHECK(notes == std::vector<std::string>{"g -> kg", "kg -> mg"});
        SQLite::Statement u(d.sql(),
                            "SELECT DISTINCT unit FROM samples WHERE trial_id = ? ORDER BY unit");
        u.bind(1, f.r.trial_id);
        std::vector<std::string> units;
        while (u.executeStep()) units.push_back(u.getColumn(0).getString());
        CHECK(units == std::vector<std::string>{"g", "kg", "mg"});
        // The analysis converts to grams: the model's 250 g/s, within 0.5 % (noise and the
        // 1 mg / 0.01 g steps over a 6 s window).
        auto an = pipeline::analyse_trial(d, std::to_string(f.r.trial_id), {});
        REQUIRE(an.flux.ok);
        CHECK(an.flux.Q_kg_s == Approx(0.250).epsilon(0.005));
    }
    SECTION(
        "a wrong baud rate (bytes, never a line) and a mute port: set-up fails, nothing written") {
        daq::LineFaults garbled;
        garbled.garble = true;
        CHECK_THROWS_WITH(record_with(db, garbled), Catch::Contains("check the baud"));
        daq::LineFaults mute;
        mute.mute = true;
        CHECK_THROWS_WITH(record_with(db, mute), Catch::Contains("no OHAUS balance answered"));
        if (fs::exists(db)) {
            SQLite::Database d(db, SQLite::OPEN_READONLY);
            CHECK(d.execAndGet("SELECT count(*) FROM trials").getInt() == 0);
        }
    }
    fs::remove_all(dir);
}

namespace {

// Noise bursts before the readings from 1 s on, every 0.3 s: for each length, the line split
// after each of its 13 bytes ("     312.45 g": the field's blanks, every digit, the point, the
// unit), so that the split falls at every position inside the number.
daq::SimulatedBalance noisy_balance(const std::vector<std::size_t>& lengths) {
    sim::AnalyticDischarge model{250.0, 1.0, 0.2, 5000.0, 0.0};
    daq::SimulatedBalanceConfig c;
    c.seed = 11;
    c.log_good_lines = true;
    double at = 1.0;
    for (auto len : lengths)
        for (std::size_t split = 0; split <= 13; ++split, at += 0.3)
            c.faults.noise.push_back({at, len, split});
    return daq::SimulatedBalance([model](double t) { return model.mass_g(t); }, c);
}

// Every stored sample is an intact line the balance sent, in the order sent, and none is
// missing; each damaged line is one bad line.
void check_noisy_trial(const std::string& db, const pipeline::AcquireResult& r,
                       const daq::SimulatedBalance& balance) {
    REQUIRE(r.status == db::TrialStatus::complete);
    auto stored = rows(db, r.trial_id);
    const auto& sent = balance.good_lines();
    REQUIRE(balance.noisy_lines_sent() > 0);
    INFO(stored.size() << " samples stored, " << sent.size() << " intact lines sent, "
                       << balance.noisy_lines_sent() << " damaged");
    REQUIRE(stored.size() == sent.size());
    for (std::size_t i = 0; i < stored.size(); ++i) {
        INFO("sample " << i);
        CHECK(stored[i].raw == sent[i]);
    }
    CHECK(static_cast<std::uint64_t>(r.bad_lines) == balance.noisy_lines_sent());
}

}  // namespace

TEST_CASE(
    "line noise under and over the framer's cap, the line split at every byte: no reading the "
    "balance did not send, every clean line kept") {
    auto dir = fs::temp_directory_path() / fs::path("siloflux-noise-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    const std::string db = (dir / "n.db").string();
    std::atomic<bool> no{false};
    SECTION("through the driver on a pseudo-terminal, in real time") {
        // 100 bytes (joined to the line: an unreadable line) and 200 bytes (an overflow: the
        // line's tail after the cut must not become a reading): 28 bursts from 1 to 9.1 s.
        auto balance = noisy_balance({100, 200});
        auto o = options(db);
        o.duration_s = 10.0;
        auto r = pipeline::acquire_from_simulated(balance, o, no);
        check_noisy_trial(db, r, balance);
        CHECK(balance.noisy_lines_sent() == 28);
    }
    SECTION("through the memory stream, the noise on both sides of the cap and at it") {
        // (At least 100 bytes: a shorter burst may be all bytes that the parser strips from a
        // line's ends, and the line then reads as the reading it is.)
        auto balance = noisy_balance({127, 128, 129, 130, 300, 5000});
        daq::MemoryBalanceStream stream(balance);
        auto o = options(db);
        o.duration_s = 31.0;
        auto r = pipeline::record_from(stream, o, no);
        check_noisy_trial(db, r, balance);
        CHECK(balance.noisy_lines_sent() == 6 * 14);
    }
    fs::remove_all(dir);
}

TEST_CASE(
    "analysis refuses a trial whose samples are not masses, naming the trial, sample and unit") {
    // A balance left in its counting mode sends "PCS": such a trial cannot give a flux.
    db::Database d(":memory:", db::OpenMode::create);
    db::TrialStart s;
    s.source = db::TrialSource::bench;
    std::int64_t id = 0;
    {
        db::TrialWriter w(d, s, std::chrono::milliseconds(0));
        id = w.id();
        for (int i = 0; i < 40; ++i)
            w.add_sample({i, 0.1 * i, 1.7e9 + 0.1 * i, 2.0 * i, i < 30 ? "g" : "PCS", true, "raw"});
        w.finish({db::TrialStatus::complete, "duration reached", 40, 0});
    }
    CHECK_THROWS_WITH(pipeline::analyse_trial(d, std::to_string(id), {}),
                      fmt::format("trial {}: sample 30 has unit 'PCS', which is not a mass", id));
    CHECK(pipeline::sample_grams(1.5, "kg", id, 0) == Approx(1500.0));
}

TEST_CASE(
    "acquire --until-drained waits through a clog when a fill is known, and ends a clog that "
    "lasts") {
    auto dir = fs::temp_directory_path() / fs::path("siloflux-clog-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    const std::string db = (dir / "c.db").string();
    // 250 g/s from 1 s; an arch when 1 kg has left (at 5 s), for `stop_s`; a 3 kg fill.
    auto record = [&](double stop_s, std::optional<double> fill_kg, double wait_s) {
        auto mass = [stop_s](double t) {
            const double flowing = std::max(0.0, t - 1.0), before = 4.0;
            const double f = flowing < before ? flowing : std::max(before, flowing - stop_s);
            return std::min(250.0 * f, 3000.0);
        };
        daq::SimulatedBalanceConfig c;
        c.seed = 9;
        daq::SimulatedBalance balance(mass, c);
        daq::MemoryBalanceStream stream(balance);
        auto o = options(db);
        o.duration_s = 120.0;  // a bound: the drain rule must end it first
        o.until_drained = true;
        o.start.fill_kg = fill_kg;
        o.clog_wait_s = wait_s;
        std::atomic<bool> no{false};
        auto r = pipeline::record_from(stream, o, no);
        db::Database d(db, db::OpenMode::existing);
        std::vector<std::string> kinds;
        for (const auto& e : db::load_events(d, r.trial_id)) kinds.push_back(e.kind);
        return std::pair{r, kinds};
    };
    auto has = [](const std::vector<std::string>& v, const char* k) {
        return std::find(v.begin(), v.end(), k) != v.end();
    };
    SECTION("a clog of 8 s with 1 of 3 kg out: waited for, the trial ends when the silo is empty") {
        auto [r, kinds] = record(8.0, 3.0, 20.0);
        REQUIRE(r.status == db::TrialStatus::complete);
        CHECK(r.reason == "the flow has ended");
        // Empty at 1 + 12 + 8 = 21 s, then 3 s still: not ended at the clog (5 + 3 s).
        CHECK(r.recording_s > 21.0);
        CHECK(r.recording_s < 26.0);
        CHECK(has(kinds, "flow_stopped"));
        CHECK(has(kinds, "flow_resumed"));
    }
    SECTION("an arch that never breaks: ended after the wait, said to be a clog") {
        auto [r, kinds] = record(1000.0, 3.0, 5.0);
        REQUIRE(r.status == db::TrialStatus::complete);
        CHECK_THAT(r.reason, Catch::Contains("did not resume within 5 s"));
        CHECK(r.recording_s < 5.0 + 3.0 + 5.0 + 1.0);
        CHECK(has(kinds, "flow_stopped"));
    }
    SECTION("no fill known: a flow that stops has ended (the record cannot tell a clog)") {
        auto [r, kinds] = record(8.0, std::nullopt, 20.0);
        REQUIRE(r.status == db::TrialStatus::complete);
        CHECK(r.reason == "the flow has ended");
        CHECK(r.recording_s < 5.0 + 3.0 + 1.0);
        CHECK_FALSE(has(kinds, "flow_stopped"));
    }
    fs::remove_all(dir);
}

TEST_CASE("a simulated trial whose pictures cannot be drawn or stored is kept, and says why") {
    // A made-up run (M_out(t) rising at 6 g/s for 2 s, three slices of one grain each: no DEM,
    // so that the sanitizers' suite keeps this cheap), recorded three times: with a drawer that
    // throws, with one whose second picture is not a PNG (nothing stored: all or none), and with
    // one that works.
    auto dir = fs::temp_directory_path() / fs::path("siloflux-pics-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    const std::string db_path = (dir / "t.db").string();
    { db::Database d(db_path, db::OpenMode::create); }
    pipeline::SimulateArgs a;
    a.dem.grains = 250;
    a.dem.silo_d_mm = 20;
    a.dem.D_mm = 8;
    a.dem.discharge_s = 2.0;
    a.drop_height_mm = 50;
    a.db = db_path;
    a.transport = pipeline::Transport::memory;
    a.quiet = true;
    const auto prepared = pipeline::prepare_simulated_trial(a);
    const std::atomic<bool> never{false};
    pipeline::DemRun run;
    run.config = a.dem.config();
    run.fill_kg = 0.02;
    for (int i = 0; i <= 400; ++i) run.samples.push_back({i / 200.0, 0.006 * i / 200.0});
    run.json = {{"Q_kg_s", 0.006}};
    for (const auto& [name, t] : {std::pair{"opening", 0.0}, {"mid", 1.0}, {"end", 2.0}})
        run.slices.push_back({name, t, {0.0}, {0.002}, {0.001}, {0.1}});
    const std::string png = test::png_head(16, 16);
    const std::vector<std::pair<pipeline::PictureMaker, std::string>> makers = {
        {[](const pipeline::DemRun&) -> std::vector<db::TrialPicture> {
             throw std::runtime_error("PLplot did not write /tmp/x/slice_mid.png");
         },
         "PLplot did not write /tmp/x/slice_mid.png"},
        {[&](const pipeline::DemRun&) {
             return std::vector<db::TrialPicture>{{"one", "", 0.0, png}, {"two", "", 0.1, "GIF"}};
         },
         "picture two of trial 2 is not a PNG"},
        {[&](const pipeline::DemRun&) {
             return std::vector<db::TrialPicture>{{"one", "", 0.0, png}};
         },
         ""}};
    std::int64_t trial = 0;
    for (const auto& [maker, error] : makers) {
        auto out = pipeline::record_simulated_trial(prepared, run, never, maker);
        ++trial;
        INFO(out.dump());
        REQUIRE(out["trial_id"] == trial);
        CHECK(out["status"] == "complete");
        CHECK(out["ok"] == true);  // the flux analysed and stored whatever the pictures did
        db::Database d(db_path, db::OpenMode::existing);
        CHECK(db::trial_analysis_records(d, trial).size() == 2);  // the flux, the DEM's own
        if (error.empty()) {
            CHECK_FALSE(out.contains("pictures_error"));
            CHECK(out["pictures"] == nlohmann::json::array({"one"}));
            CHECK(db::list_trial_pictures(d, trial).size() == 1);
        } else {
            CHECK_THAT(out["pictures_error"].get<std::string>(), Catch::Contains(error));
            CHECK(out["pictures"].empty());
            CHECK(db::list_trial_pictures(d, trial).empty());
        }
    }
    fs::remove_all(dir);
}
