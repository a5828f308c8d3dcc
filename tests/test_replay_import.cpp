// Raw captures, reparse, replay and CSV import, through the binary.
#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <fmt/format.h>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>

#include "daq/importers.hpp"
#include "daq/ohaus_protocol.hpp"
#include "db/catalog.hpp"
#include "db/database.hpp"
#include "db/pictures.hpp"
#include "db/trials.hpp"
#include "png_head.hpp"
#include "process.hpp"

using namespace siloflux;
using test::bin;
using test::run;
namespace fs = std::filesystem;

namespace {
struct Row {
    long seq;
    double t;
    double value;
    std::string unit;
    int stable;
    std::string raw;
    bool operator==(const Row&) const = default;
};
std::vector<Row> rows(const std::string& db_path, long trial) {
    db::Database d(db_path, db::OpenMode::existing);
    SQLite::Statement q(
        d.sql(),
        "SELECT seq, t_s, value, unit, stable, raw FROM samples WHERE trial_id = ? ORDER BY seq");
    q.bind(1, static_cast<std::int64_t>(trial));
    std::vector<Row> out;
    while (q.executeStep())
        out.push_back({q.getColumn(0).getInt64(), q.getColumn(1).getDouble(),
                       q.getColumn(2).getDouble(), q.getColumn(3).getString(),
                       q.getColumn(4).getInt(), q.getColumn(5).getString()});
    return out;
}
int trials(const std::string& db_path) {
    db::Database d(db_path, db::OpenMode::existing);
    return d.sql().execAndGet("SELECT count(*) FROM trials").getInt();
}
}  // namespace

TEST_CASE("capture, reparse and replay reproduce the recorded trial") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/r.db", cap = dir + "/cap.txt";
    test::Background scale({bin(), "sim-scale", "--flux-g-s", "60", "--open-at", "0.5"});
    auto port = scale.first_line();
    REQUIRE(run({bin(), "acquire", "--port", port, "--db", db_path, "--duration", "3", "--quiet",
                 "--capture", cap})
                .exit_code == 0);
    auto orig = rows(db_path, 1);
    REQUIRE(orig.size() >= 28);
    // An existing capture is never overwritten.
    auto again = run({bin(), "acquire", "--port", port, "--db", db_path, "--duration", "1",
                      "--quiet", "--capture", cap});
    CHECK(again.exit_code == 2);
    CHECK(again.err.find("exists already") != std::string::npos);

    // reparse: the same values, flags, sequence numbers and raw lines; times from the capture's
    // own stamps (taken at the same reads, microseconds apart).
    auto rp = run({bin(), "reparse", cap, "--db", db_path, "--trial", "1", "--json"});
    INFO(rp.err);
    REQUIRE(rp.exit_code == 0);
    long rid = nlohmann::json::parse(rp.out)["trial_id"];
    auto re = rows(db_path, rid);
    REQUIRE(re.size() == orig.size());
    for (std::size_t i = 0; i < re.size(); ++i) {
        CHECK(re[i].seq == orig[i].seq);
        CHECK(re[i].value == orig[i].value);
        CHECK(re[i].stable == orig[i].stable);
        CHECK(re[i].raw == orig[i].raw);
        CHECK(re[i].t == Approx(orig[i].t).margin(1e-3));  // the same read, stamped twice
    }
    // replay in-process, at full speed and 5x: exactly the original, times included.
    for (std::vector<std::string> speed : {std::vector<std::string>{"--max"}, {"--speed", "5"}}) {
        std::vector<std::string> argv{bin(), "replay", "--db", db_path, "--trial", "1", "--json"};
        argv.insert(argv.end(), speed.begin(), speed.end());
        auto r = run(argv);
        INFO(r.err);
        REQUIRE(r.exit_code == 0);
        long id = nlohmann::json::parse(r.out)["trial_id"];
        CHECK(rows(db_path, id) == orig);
        db::Database d(db_path, db::OpenMode::existing);
        SQLite::Statement q(d.sql(),
                            "SELECT source, parent_trial_id, time_scale, settings_json FROM trials "
                            "WHERE id = ?");
        q.bind(1, static_cast<std::int64_t>(id));
        REQUIRE(q.executeStep());
        CHECK(q.getColumn(0).getString() == "replay");
        CHECK(q.getColumn(1).getInt64() == 1);
        // Its times are the original's, so its clock is too; the pace it was played at is kept.
        CHECK(q.getColumn(2).getDouble() == 1.0);
        const auto settings = nlohmann::json::parse(q.getColumn(3).getString());
        if (speed[0] == "--max")
            CHECK(settings["replay_speed"] == "max");
        else
            CHECK(settings["replay_speed"] == 5.0);
    }
    // replay --to-pty, acquired by a second acquire: the same values, flags and raw lines, the
    // times within 20 ms (the bound: the pty, the scheduler and the 2 ms poll of the
    // player).
    {
        test::Background player({bin(), "replay", "--db", db_path, "--trial", "1", "--to-pty"});
        auto pport = player.first_line();
        auto acq = run({bin(), "acquire", "--port", pport, "--db", db_path, "--duration", "3.5",
                        "--quiet", "--json"});
        INFO(acq.err);
        REQUIRE(acq.exit_code == 0);
        auto j = nlohmann::json::parse(acq.out);
        CHECK(j["source"] == "replay");
        {  // The recorder knows what it recorded: a copy of trial 1, in real time.
            db::Database d(db_path, db::OpenMode::existing);
            auto t = db::find_trial(d, std::to_string(j["trial_id"].get<long>()));
            CHECK(t.copy_kind == db::CopyKind::replay);
            CHECK(t.copy_of_uid == db::find_trial(d, "1").uid);
            REQUIRE(t.parent_trial_id);
            CHECK(*t.parent_trial_id == 1);
            REQUIRE(t.time_scale);
            CHECK(*t.time_scale == 1.0);
        }
        auto got = rows(db_path, j["trial_id"]);
        REQUIRE(got.size() == orig.size());
        // A replayed line comes within 20 ms of its recorded time. The sanitized build (-O0, two
        // tests at once on two cores) is allowed 50 ms: a CI run saw one line 33 ms late there.
#ifdef SILOFLUX_SANITIZED_BINARY
        const double late = 0.05;
#else
        const double late = 0.02;
#endif
        for (std::size_t i = 0; i < got.size(); ++i) {
            CHECK(got[i].value == orig[i].value);
            CHECK(got[i].stable == orig[i].stable);
            CHECK(got[i].raw == orig[i].raw);
            CHECK(got[i].t == Approx(orig[i].t).margin(late));
        }
    }
    // Played twice as fast and recorded again: the copy says its clock is compressed.
    {
        test::Background player(
            {bin(), "replay", "--db", db_path, "--trial", "1", "--to-pty", "--speed", "2"});
        auto pport = player.first_line();
        auto acq = run({bin(), "acquire", "--port", pport, "--db", db_path, "--duration", "2",
                        "--quiet", "--json"});
        INFO(acq.err);
        REQUIRE(acq.exit_code == 0);
        db::Database d(db_path, db::OpenMode::existing);
        auto t = db::find_trial(
            d, std::to_string(nlohmann::json::parse(acq.out)["trial_id"].get<long>()));
        REQUIRE(t.time_scale);
        CHECK(*t.time_scale == 2.0);
        CHECK(t.copy_of_uid == db::find_trial(d, "1").uid);
        // The player's banner says Ctrl-C ends it: 4 s after the recorder is done (the last line
        // went out about 1.5 s after the start), the device is still there. It used to close 3 s
        // after the last line, and a recorder without --duration then looked for it for ever.
        CHECK(fs::exists(pport));
        CHECK(player.wait(std::chrono::seconds(4)) == -1);  // -1: still running, then ended
    }
    // Bad captures: named with the line, nothing written.
    int before = trials(db_path);
    std::ofstream(dir + "/notcap.txt") << "hello\n";
    CHECK(run({bin(), "import", dir + "/notcap.txt", "--db", db_path, "--format", "capture"})
              .exit_code == 2);
    std::ofstream(dir + "/badcap.txt")
        << "# siloflux capture 1\nR 0.1 ok\\x0D\\x0A\nR 0.05 back in time\n";
    auto bc = run({bin(), "reparse", dir + "/badcap.txt", "--db", db_path});
    CHECK(bc.exit_code == 2);
    CHECK(bc.err.find("line 3") != std::string::npos);
    std::ofstream(dir + "/badesc.txt") << "# siloflux capture 1\nR 0.1 \\q\n";
    CHECK(run({bin(), "reparse", dir + "/badesc.txt", "--db", db_path}).exit_code == 2);
    // A time beyond 1e9 s (found by fuzz_capture: it overflowed the nanosecond clock) or before 0.
    for (const char* t : {"1444444444444444.0", "-1"}) {
        std::ofstream(dir + "/badtime.txt")
            << "# siloflux capture 1\nR 0.1 ok\\x0D\\x0A\nR " << t << " 1\\x0A\n";
        auto bt = run({bin(), "reparse", dir + "/badtime.txt", "--db", db_path});
        INFO(t << ": " << bt.err);
        CHECK(bt.exit_code == 2);
        CHECK(bt.err.find("line 3") != std::string::npos);
    }
    CHECK(run({bin(), "replay", "--db", db_path, "--trial", "1", "--speed", "1e-300"}).exit_code ==
          2);
    CHECK(run({bin(), "replay", "--db", db_path, "--trial", "99"}).exit_code == 2);
    CHECK(run({bin(), "replay", "--db", db_path, "--trial", "1", "--speed", "0"}).exit_code == 2);
    CHECK(trials(db_path) == before);
    CHECK(scale.terminate() == 0);
    fs::remove_all(dir);
}

TEST_CASE(
    "CSV imports: siloflux's export, spreadsheet exports, units from the header, malformed files") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/i.db";
    // A spreadsheet export: semicolons, decimal commas, time in ms, mass in kg.
    std::ofstream(dir + "/sheet.csv")
        << "Time (ms);Mass (kg);Note\n0;0,000;a\n100;0,0125;b\n200;0,0250;c\n300;0,0375;d\n";
    auto r = run({bin(), "import", dir + "/sheet.csv", "--db", db_path, "--json"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    auto s = rows(db_path, nlohmann::json::parse(r.out)["trial_id"]);
    REQUIRE(s.size() == 4);
    CHECK(s[2].t == Approx(0.2));
    CHECK(s[2].unit == "kg");
    CHECK(s[2].value == Approx(0.025));
    // A logger's comma CSV with other names, given by flags.
    std::ofstream(dir + "/logger.csv") << "stamp,reading_grams\n1.5,10.00\n1.6,10.50\n1.7,11.00\n";
    auto r2 = run({bin(), "import", dir + "/logger.csv", "--db", db_path, "--time-col", "stamp",
                   "--mass-col", "reading_grams", "--unit", "g", "--json"});
    INFO(r2.err);
    REQUIRE(r2.exit_code == 0);
    auto s2 = rows(db_path, nlohmann::json::parse(r2.out)["trial_id"]);
    REQUIRE(s2.size() == 3);
    CHECK(s2[1].t == Approx(0.1));  // times from the first row
    CHECK(s2[1].value == 10.5);
    int before = trials(db_path);
    struct Bad {
        const char* name;
        const char* text;
        const char* needle;
    };
    for (const auto& b : std::vector<Bad>{
             {"badnum.csv", "t_s,mass_g\n0,1\n0.1,abc\n", "line 3"},
             {"backwards.csv", "t_s,mass_g\n0,1\n0.1,2\n0.05,3\n", "line 4"},
             {"fields.csv", "t_s,mass_g\n0,1\n0.1\n", "line 3"},
             {"nocols.csv", "when,what\n0,1\n", "--time-col"},
             {"empty.csv", "t_s,mass_g\n", "no data"},
             // Times beyond max_record_time_s (1e9 s) would overflow the driver's clock.
             {"huge.csv", "t_s,mass_g\n0,1\n1e15,2\n", "line 3"},
             {"hugemin.csv", "time (min),mass_g\n0,1\n1e300,2\n", "line 3"},
         }) {
        std::ofstream(dir + "/" + b.name) << b.text;
        auto res = run({bin(), "import", dir + "/" + b.name, "--db", db_path});
        INFO(b.name << ": " << res.err);
        CHECK(res.exit_code == 2);
        CHECK(res.err.find(b.needle) != std::string::npos);
    }
    CHECK(run({bin(), "import", dir + "/logger.csv", "--db", db_path, "--time-col", "nope"})
              .exit_code == 2);
    CHECK(run({bin(), "import", dir + "/logger.csv", "--db", db_path, "--unit", "furlong",
               "--time-col", "stamp", "--mass-col", "reading_grams"})
              .exit_code == 2);
    CHECK(run({bin(), "import", dir + "/missing.csv", "--db", db_path}).exit_code == 2);
    CHECK(
        run({bin(), "import", dir + "/sheet.csv", "--db", db_path, "--format", "xlsx"}).exit_code ==
        2);
    CHECK(
        run({bin(), "import", dir + "/sheet.csv", "--db", db_path, "--grain", "sand"}).exit_code ==
        2);
    CHECK(trials(db_path) == before);
    fs::remove_all(dir);
}

namespace {

TEST_CASE(
    "CSV units and times read or refused: pounds, epoch milliseconds, implausible "
    "intervals, and the same file imported once") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/u.db";
    // 10 Hz, 50 g/s: in pounds (1 lb = 453.59237 g), 0.0110231 lb a reading.
    {
        std::ofstream f(dir + "/lb.csv");
        f << "time (s),mass (lb)\n";
        for (int i = 0; i < 20; ++i)
            f << fmt::format("{:.1f},{:.7f}\n", 0.1 * i, 5.0 * i / 453.59237);
    }
    auto r = run(
        {bin(), "import", dir + "/lb.csv", "--db", db_path, "--mass-col", "mass (lb)", "--json"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    auto s = rows(db_path, nlohmann::json::parse(r.out)["trial_id"]);
    REQUIRE(s.size() == 20);
    CHECK(s[10].unit == "lb");
    // Read back in grams: 50 g at 1.0 s (7 decimals of a pound: 5e-5 g).
    CHECK(*daq::ohaus::to_grams(s[10].value, s[10].unit) == Approx(50.0).margin(1e-4));
    // The same bytes again: refused, naming the trial; --again: a copy of it.
    auto again = run({bin(), "import", dir + "/lb.csv", "--db", db_path});
    CHECK(again.exit_code == 2);
    CHECK_THAT(again.err, Catch::Contains("already imported as trial 1"));
    auto forced = run({bin(), "import", dir + "/lb.csv", "--db", db_path, "--again", "--json"});
    REQUIRE(forced.exit_code == 0);
    {
        db::Database d(db_path, db::OpenMode::existing);
        auto t = db::find_trial(
            d, std::to_string(nlohmann::json::parse(forced.out)["trial_id"].get<long>()));
        CHECK(t.copy_kind == db::CopyKind::import);
        CHECK(t.copy_of_uid == db::find_trial(d, "1").uid);
    }
    // Epoch milliseconds (a logger's `timestamp`): read as ms, and said so.
    {
        std::ofstream f(dir + "/epoch.csv");
        f << "timestamp,mass_g\n";
        for (int i = 0; i < 20; ++i)
            f << fmt::format("{},{:.2f}\n", 1766000000000LL + 100 * i, 5.0 * i);
    }
    r = run({bin(), "import", dir + "/epoch.csv", "--db", db_path, "--time-col", "timestamp",
             "--json"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    CHECK_THAT(r.out, Catch::Contains("epoch milliseconds"));
    s = rows(db_path, nlohmann::json::parse(r.out)["trial_id"]);
    REQUIRE(s.size() == 20);
    CHECK(s[10].t == Approx(1.0).margin(1e-9));
    // Milliseconds in a column that does not say so: refused, the likely unit named; then read
    // with --time-unit ms.
    {
        std::ofstream f(dir + "/ms.csv");
        f << "t,mass_g\n";
        for (int i = 0; i < 20; ++i) f << fmt::format("{},{:.2f}\n", 100 * i, 5.0 * i);
    }
    r = run({bin(), "import", dir + "/ms.csv", "--db", db_path});
    CHECK(r.exit_code == 2);
    CHECK_THAT(r.err, Catch::Contains("median interval between readings is 100 s") &&
                          Catch::Contains("--time-unit ms"));
    r = run({bin(), "import", dir + "/ms.csv", "--db", db_path, "--time-unit", "ms", "--json"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    CHECK(rows(db_path, nlohmann::json::parse(r.out)["trial_id"])[10].t == Approx(1.0));
    // A time column that never advances (a counter stuck at its largest value, found by its
    // name `timestamp`): refused, not stored as a record whose samples share one time.
    {
        const int had = trials(db_path);
        std::ofstream f(dir + "/stuck.csv");
        f << "timestamp,mass_g\n";
        for (int i = 0; i < 20; ++i) f << fmt::format("2147483647,{:.2f}\n", 5.0 * i);
        f.close();
        r = run({bin(), "import", dir + "/stuck.csv", "--db", db_path});
        CHECK(r.exit_code == 2);
        CHECK_THAT(r.err, Catch::Contains("the time column 'timestamp' does not advance: 19 of "
                                          "its 19 steps between readings are 0"));
        CHECK(trials(db_path) == had);
    }
    const int before = trials(db_path);
    struct Bad {
        std::vector<std::string> args;
        const char* header;
        const char* needle;
    };
    for (const auto& b : std::vector<Bad>{
             {{}, "time (s),mass (stone)", "the unit 'stone', which is not a mass unit"},
             {{"--unit", "g"}, "time (s),mass (kg)", "says kg, --unit says g"},
             {{}, "time (days),mass_g", "the unit 'days', which is not s, ms, min or h"},
             {{"--time-unit", "ms"}, "time (s),mass_g", "says s, --time-unit says ms"},
             {{"--time-unit", "fortnight"}, "t,mass_g", "--time-unit must be s, ms, min or h"},
         }) {
        std::ofstream f(dir + "/bad.csv");
        f << b.header << "\n";
        for (int i = 0; i < 5; ++i) f << fmt::format("{:.1f},{}\n", 0.1 * i, i);
        f.close();
        std::vector<std::string> args = {bin(), "import", dir + "/bad.csv", "--db", db_path};
        args.insert(args.end(), b.args.begin(), b.args.end());
        auto res = run(args);
        INFO(b.header << ": " << res.err);
        CHECK(res.exit_code == 2);
        CHECK_THAT(res.err, Catch::Contains(b.needle));
    }
    CHECK(trials(db_path) == before);
    fs::remove_all(dir);
}

struct Event {
    std::optional<double> t;
    std::string kind, note;
    bool operator==(const Event&) const = default;
};
std::vector<Event> events(const std::string& db_path, long trial) {
    db::Database d(db_path, db::OpenMode::existing);
    std::vector<Event> out;
    for (const auto& e : db::load_events(d, trial))
        if (e.kind != "recording_ended") out.push_back({e.t_s, e.kind, e.note});
    return out;
}

// A bench trial as a balance that paused would leave it: lines completing in one read share a
// stamp (0.123456789 s, to the last digit), an operator's opening mark, a clog, a disconnect;
// the catalog's grain, aperture and silo, a fill, an operator, notes.
long paused_trial(const std::string& db_path) {
    db::Database d(db_path, db::OpenMode::create);
    db::load_paper_catalog(d);
    db::TrialStart s;
    s.source = db::TrialSource::bench;
    s.grain_id = db::find_grain(d, "glass-1.15").id;
    s.aperture_id = db::find_aperture(d, "D20.0").id;
    s.silo_id = db::find_silo(d, "steel-102").id;
    s.fill_kg = 3.25;
    s.operator_name = "ana";
    s.notes = "batch dried 24 h, \"as usual\"";
    db::TrialWriter w(d, s, std::chrono::hours(1));
    const double times[] = {0.0, 0.1, 0.123456789, 0.123456789, 0.123456789, 0.4, 1.3, 1.4};
    long seq = 0;
    for (double t : times) {
        const double v = 100.0 + 12.5 * static_cast<double>(seq);
        const bool stable = seq != 3;
        auto line = daq::ohaus::format_weight_line(v, "g", stable, 2);
        w.add_sample({seq, t, 1.8e9 + t, v, "g", stable, daq::ohaus::escape_raw(line)});
        ++seq;
    }
    w.add_raw_line(0.2, "header", "Explorer EX602");
    w.add_event(0.05, "aperture_opened", "operator's mark");
    w.add_event(0.4, "disconnected", "reading /dev/ttyUSB0 failed, comma, here");
    w.add_event(1.2, "reconnected", "after 0.8 s");
    w.add_event(std::nullopt, "mark", "no time");
    w.finish({db::TrialStatus::complete, "duration", seq, 0});
    return w.id();
}

}  // namespace

TEST_CASE(
    "trials export then import gives the trial back: equal times, events, metadata, exact times") {
    auto dir = test::temp_dir();
    const std::string a = dir + "/a.db", b = dir + "/b.db";
    const long id = paused_trial(a);
    const auto orig = rows(a, id);
    const auto ev = events(a, id);
    // Two pictures with the trial (a PNG's first bytes, then every byte value): the JSON export
    // carries them, byte for byte.
    std::string every_byte;
    for (int i = 0; i < 256; ++i) every_byte += static_cast<char>(i);
    const std::string png = test::png_head(1004, 550, every_byte);
    {
        db::Database d(a, db::OpenMode::existing);
        db::store_trial_pictures(d, id,
                                 {{"slice_opening", "at the opening", 0.0, png},
                                  {"slice_end", "at the end", 1.5, png + "x"}});
    }
    REQUIRE(orig.size() == 8);
    REQUIRE(ev.size() == 4);
    REQUIRE(run({bin(), "catalog", "load-paper", "--db", b}).exit_code == 0);
    for (const char* format : {"csv", "json"}) {
        INFO(format);
        const std::string file = dir + "/t." + format;
        auto ex = run({bin(), "trials", "export", std::to_string(id), "--db", a, "--format", format,
                       "--out", file});
        INFO(ex.err);
        REQUIRE(ex.exit_code == 0);
        auto im = run({bin(), "import", file, "--db", b, "--json"});
        INFO(im.err);
        REQUIRE(im.exit_code == 0);
        long copy = nlohmann::json::parse(im.out)["trial_id"];
        CHECK(rows(b, copy) == orig);  // every sample: seq, time to the bit, value, flag, raw line
        CHECK(events(b, copy) == ev);
        db::Database d(b, db::OpenMode::existing);
        auto t = db::find_trial(d, std::to_string(copy));
        db::Database da(a, db::OpenMode::existing);
        auto o = db::find_trial(da, std::to_string(id));
        CHECK(t.copy_kind == db::CopyKind::import);
        CHECK(t.copy_of_uid == o.uid);   // a copy of that trial, wherever it is
        CHECK_FALSE(t.parent_trial_id);  // (not in this database)
        {                                // both carry the metadata and the pictures
            CHECK(t.grain == "glass-1.15");
            CHECK(t.aperture == "D20.0");
            CHECK(t.silo == "steel-102");
            CHECK(t.fill_kg == Approx(3.25));
            CHECK(t.operator_name == "ana");
            CHECK(t.notes == o.notes);
            auto pics = db::list_trial_pictures(d, copy);
            REQUIRE(pics.size() == 2);
            CHECK(pics[0].name == "slice_opening");
            CHECK(pics[0].caption == "at the opening");
            CHECK(pics[1].t_s == 1.5);
            CHECK(pics[1].width_px == 1004);
            CHECK(pics[1].height_px == 550);
            CHECK(db::load_trial_picture(d, copy, "slice_opening").value().png == png);
            CHECK(db::load_trial_picture(d, copy, "slice_end").value().png == png + "x");
            CHECK(nlohmann::json::parse(im.out)["pictures"] == 2);
        }
    }
    // Imported again into the database that holds the original: linked to it, its catalog
    // entries taken.
    auto ex = run(
        {bin(), "trials", "export", std::to_string(id), "--db", a, "--out", dir + "/again.csv"});
    REQUIRE(ex.exit_code == 0);
    auto im = run({bin(), "import", dir + "/again.csv", "--db", a, "--json"});
    INFO(im.err);
    REQUIRE(im.exit_code == 0);
    {
        db::Database d(a, db::OpenMode::existing);
        auto t = db::find_trial(
            d, std::to_string(nlohmann::json::parse(im.out)["trial_id"].get<long>()));
        REQUIRE(t.parent_trial_id);
        CHECK(*t.parent_trial_id == id);
        CHECK(t.grain == "glass-1.15");
        CHECK(t.fill_kg == Approx(3.25));
    }
    // Several trials in one file (--all): as many trials.
    for (const char* format : {"csv", "json"}) {
        const std::string file = dir + "/all." + format;
        REQUIRE(
            run({bin(), "trials", "export", "--all", "--db", a, "--format", format, "--out", file})
                .exit_code == 0);
        const int before = trials(b);
        auto all = run({bin(), "import", file, "--db", b, "--json"});
        INFO(format << ": " << all.err);
        REQUIRE(all.exit_code == 0);
        CHECK(trials(b) == before + 2);
        CHECK(nlohmann::json::parse(all.out).size() == 2);
    }
    // And through an in-process replay: the events come along.
    auto rp = run({bin(), "replay", "--db", a, "--trial", std::to_string(id), "--max", "--json"});
    INFO(rp.err);
    REQUIRE(rp.exit_code == 0);
    long rid = nlohmann::json::parse(rp.out)["trial_id"];
    CHECK(rows(a, rid) == orig);
    CHECK(events(a, rid) == ev);
    fs::remove_all(dir);
}

TEST_CASE("a JSON export with a damaged picture is refused, the picture named, nothing imported") {
    auto dir = test::temp_dir();
    const std::string a = dir + "/a.db", b = dir + "/b.db";
    const long id = paused_trial(a);
    const std::string png = test::png_head(16, 16);
    {
        db::Database d(a, db::OpenMode::existing);
        db::store_trial_pictures(d, id, {{"slice_mid", "", 0.5, png}});
    }
    REQUIRE(run({bin(), "catalog", "load-paper", "--db", b}).exit_code == 0);
    auto ex = run({bin(), "trials", "export", std::to_string(id), "--db", a, "--format", "json"});
    REQUIRE(ex.exit_code == 0);
    const auto good = nlohmann::json::parse(ex.out);
    REQUIRE(good["pictures"].size() == 1);
    const int before = trials(b);
    for (const auto& [change, says] : std::vector<std::pair<std::string, std::string>>{
             {"not base64", "picture slice_mid: png_base64 is not base64"},
             {"R0lGODlhAQABAAAAACw=", "picture slice_mid of trial"},  // a GIF's bytes
             {"", "not a PNG"},
             {"drop", "a picture without its name and png_base64"}}) {
        auto j = good;
        if (change == "drop")
            j["pictures"][0].erase("png_base64");
        else
            j["pictures"][0]["png_base64"] = change;
        const auto file = dir + "/bad.json";
        std::ofstream(file) << j.dump();
        auto im = run({bin(), "import", file, "--db", b});
        INFO(change << ": " << im.err);
        CHECK(im.exit_code == 2);
        CHECK_THAT(im.err, Catch::Contains(says));
        CHECK(trials(b) == before);
    }
    fs::remove_all(dir);
}

TEST_CASE(
    "reparse checks that the capture is the trial's, and an import of a capture without readings "
    "is refused") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/r.db", cap1 = dir + "/c1.txt", cap2 = dir + "/c2.txt";
    REQUIRE(run({bin(), "catalog", "load-paper", "--db", db_path}).exit_code == 0);
    test::Background scale({bin(), "sim-scale", "--flux-g-s", "60", "--open-at", "0.5"});
    auto port = scale.first_line();
    REQUIRE(run({bin(), "acquire", "--port", port, "--db", db_path, "--duration", "2", "--quiet",
                 "--capture", cap1, "--grain", "glass-1.15", "--aperture", "D20.0"})
                .exit_code == 0);
    REQUIRE(run({bin(), "acquire", "--port", port, "--db", db_path, "--duration", "2", "--quiet",
                 "--capture", cap2})
                .exit_code == 0);
    // The capture of trial 1 given as trial 2's: refused, naming both.
    auto wrong = run({bin(), "reparse", cap1, "--db", db_path, "--trial", "2"});
    CHECK(wrong.exit_code == 2);
    CHECK_THAT(wrong.err, Catch::Contains("not of trial 2"));
    // Without --trial: the trial the capture names, with its grain and aperture.
    auto right = run({bin(), "reparse", cap1, "--db", db_path, "--json"});
    INFO(right.err);
    REQUIRE(right.exit_code == 0);
    {
        db::Database d(db_path, db::OpenMode::existing);
        auto t = db::find_trial(
            d, std::to_string(nlohmann::json::parse(right.out)["trial_id"].get<long>()));
        CHECK(t.copy_kind == db::CopyKind::reparse);
        REQUIRE(t.parent_trial_id);
        CHECK(*t.parent_trial_id == 1);
        CHECK(t.grain == "glass-1.15");
        CHECK(t.aperture == "D20.0");
    }
    // A capture whose recording has no reading is refused like an empty CSV.
    std::ofstream(dir + "/empty.txt")
        << "# siloflux capture 1 port=x\nE 0.1 recording_started\nR 0.2 OK!\\x0D\\x0A\n";
    auto empty = run({bin(), "import", dir + "/empty.txt", "--db", db_path});
    CHECK(empty.exit_code == 2);
    CHECK_THAT(empty.err, Catch::Contains("no reading"));
    // A binary file is named, never echoed raw.
    {
        std::ofstream bin_file(dir + "/blob.csv", std::ios::binary);
        for (int k = 0; k < 300; ++k) bin_file.put(static_cast<char>((k * 37) % 256));
    }
    auto blob = run({bin(), "import", dir + "/blob.csv", "--db", db_path});
    CHECK(blob.exit_code == 2);
    for (unsigned char c : blob.err) CHECK((c == '\n' || (c >= 0x20 && c < 0x7f)));
    CHECK(blob.err.size() < 600);
    CHECK(scale.terminate() == 0);
    fs::remove_all(dir);
}

namespace {

std::string fixture(const std::string& name) {
    return std::string(SILOFLUX_TESTS_DIR) + "/fixtures/import/" + name;
}

// Every fixture is 2 s at 10 Hz of a 50 g/s discharge: 5 g a reading, from 0.
void check_fixture_record(const daq::ImportedTrial& t) {
    REQUIRE(t.lines.size() == 21);
    for (std::size_t i = 0; i < t.lines.size(); ++i) {
        INFO("reading " << i << ": " << t.lines[i].bytes);
        // Times of day carry a tenth of a second; 1e-6 s is far below it and above the
        // rounding of 0.1 i in binary.
        CHECK(t.lines[i].t_s == Approx(0.1 * static_cast<double>(i)).margin(1e-6));
        const auto p = daq::ohaus::parse_line(t.lines[i].bytes);
        REQUIRE(p.weight);
        CHECK(*daq::ohaus::to_grams(p.weight->value, p.weight->unit) ==
              Approx(5.0 * static_cast<double>(i)).margin(1e-9));
    }
}

}  // namespace

TEST_CASE(
    "other loggers' files: CR line ends, times of day and ISO date-times, units in the values, "
    "localised headers, no header") {
    SECTION("OHAUS SPDC: CR-only line ends, a date column beside the time of day, 12.34 g") {
        auto t = daq::read_csv(fixture("spdc_cr_time_of_day.csv"), {});
        REQUIRE(t.size() == 1);
        check_fixture_record(t[0]);
        // The unit the values carry may also be said, when it is the same.
        daq::CsvOptions o;
        o.unit = "g";
        check_fixture_record(daq::read_csv(fixture("spdc_cr_time_of_day.csv"), o).at(0));
        o.unit = "lb";
        CHECK_THROWS_WITH(daq::read_csv(fixture("spdc_cr_time_of_day.csv"), o),
                          Catch::Contains("line 2: the mass '0.00 g' is in g, but --unit says lb"));
    }
    SECTION("Kern: ISO date-times, a German header, semicolons and decimal commas") {
        check_fixture_record(daq::read_csv(fixture("kern_iso_datetime.csv"), {}).at(0));
    }
    SECTION("a localised header with units, its column named without them") {
        check_fixture_record(daq::read_csv(fixture("kern_zeit_masse.csv"), {}).at(0));
        daq::CsvOptions o;
        o.time_col = "Zeit";
        o.mass_col = "Masse";
        check_fixture_record(daq::read_csv(fixture("kern_zeit_masse.csv"), o).at(0));
    }
    SECTION("a time of day across midnight, unstable readings marked") {
        auto t = daq::read_csv(fixture("midnight.csv"), {}).at(0);
        check_fixture_record(t);
        for (std::size_t i = 0; i < t.lines.size(); ++i)
            CHECK(daq::ohaus::parse_line(t.lines[i].bytes).weight->stable == (i % 5 != 1));
    }
    SECTION("no header: columns by number, refused without them") {
        CHECK_THROWS_WITH(
            daq::read_csv(fixture("headerless.csv"), {}),
            Catch::Contains("has no header row") && Catch::Contains("--time-col N --mass-col N"));
        daq::CsvOptions o;
        o.time_col = "1";
        o.mass_col = "2";
        check_fixture_record(daq::read_csv(fixture("headerless.csv"), o).at(0));
        o.mass_col = "3";
        CHECK_THROWS_WITH(daq::read_csv(fixture("headerless.csv"), o),
                          Catch::Contains("no column 3 (it has 2; 1 is the first)"));
        o.mass_col = "mass";
        CHECK_THROWS_WITH(daq::read_csv(fixture("headerless.csv"), o),
                          Catch::Contains("give the column's number, not 'mass'"));
    }
    SECTION("what a clock's time cannot be: refused, naming the line") {
        auto dir = test::temp_dir();
        struct Bad {
            const char* text;
            const char* needle;
        };
        for (const auto& b : std::vector<Bad>{
                 {"date,time,mass\n01/05/2026,10:00:00.0,1\n01/05/2026,10:00:00.1,2\n",
                  "may be day/month or month/day"},
                 {"date,time,mass\n2026-02-30,10:00:00.0,1\n", "no day 2026-02-30"},
                 {"time,mass\n10:00:00.0,1\n10:00:00.1,2\n7.5,3\n",
                  "line 4: the time '7.5' is not a time of day or a date and time, as the rows"},
                 {"time,mass\n0.1,1\n10:00:00.1,2\n",
                  "line 3: the time '10:00:00.1' is not a number, as"},
                 {"time,mass\n25:00:00.0,1\n", "line 2: the time '25:00:00.0' is not"},
                 {"time,mass\n10:00:00.0,1 furlong\n",
                  "line 2: the mass '1 furlong' is not a number"},
             }) {
            std::ofstream(dir + "/bad.csv") << b.text;
            INFO(b.text);
            CHECK_THROWS_WITH(daq::read_csv(dir + "/bad.csv", {}), Catch::Contains(b.needle));
        }
        daq::CsvOptions o;
        o.time_unit = "ms";
        CHECK_THROWS_WITH(
            daq::read_csv(fixture("midnight.csv"), o),
            Catch::Contains("is a clock's time") && Catch::Contains("leave --time-unit out"));
        fs::remove_all(dir);
    }
}

TEST_CASE("import of another logger's file through the command: its samples as the file says") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/l.db";
    auto r = run({bin(), "import", fixture("spdc_cr_time_of_day.csv"), "--db", db_path, "--json"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    const auto j = nlohmann::json::parse(r.out);
    CHECK(j["source"] == "import");     // the name, not the enum's number
    CHECK(j["copy_of_uid"].is_null());  // not a copy: null, not ""
    const auto s = rows(db_path, j["trial_id"]);
    REQUIRE(s.size() == 21);
    CHECK(s[20].t == Approx(2.0).margin(1e-6));
    CHECK(s[20].value == Approx(100.0));
    CHECK(s[20].unit == "g");
    auto h = run({bin(), "import", fixture("headerless.csv"), "--db", db_path});
    CHECK(h.exit_code == 2);
    CHECK_THAT(h.err, Catch::Contains("has no header row"));
    fs::remove_all(dir);
}

TEST_CASE("docs/database.md's SQL for M(t) in grams converts every unit as siloflux does") {
    // The query as the page gives it, run on a trial with one sample in each unit.
    std::ifstream page(std::string(SILOFLUX_TESTS_DIR) + "/../docs/database.md");
    REQUIRE(page);
    std::stringstream text;
    text << page.rdbuf();
    const auto doc = text.str();
    const auto from = doc.find("-- M(t) of trial 3 in grams");
    REQUIRE(from != std::string::npos);
    const auto select = doc.find("SELECT", from), end = doc.find(';', select);
    REQUIRE(end != std::string::npos);
    std::string sql = doc.substr(select, end - select);
    const auto at = sql.find("trial_id = 3");
    REQUIRE(at != std::string::npos);
    db::Database d(":memory:", db::OpenMode::create);
    std::int64_t id = 0;
    const std::vector<std::string> units = {"g",  "mg",  "kg",    "ct", "oz", "ozt",
                                            "lb", "dwt", "grain", "gr", "GN"};
    {
        db::TrialWriter w(d, db::TrialStart{});
        id = w.id();
        std::int64_t seq = 0;
        for (const auto& u : units) {
            db::SampleRow s;
            s.seq = seq, s.t_s = static_cast<double>(seq), s.value = 2.0, s.unit = u;
            w.add_sample(s);
            ++seq;
        }
        w.finish({db::TrialStatus::complete, "test", static_cast<std::int64_t>(units.size()), 0});
    }
    sql.replace(at, 12, fmt::format("trial_id = {}", id));
    SQLite::Statement q(d.sql(), sql);
    std::size_t i = 0;
    for (; q.executeStep(); ++i) {
        REQUIRE(i < units.size());
        INFO(units[i]);
        REQUIRE_FALSE(q.getColumn(1).isNull());
        const auto g = daq::ohaus::grams_per_unit(units[i]);
        REQUIRE(g);
        CHECK(q.getColumn(1).getDouble() == Approx(2.0 * *g).epsilon(1e-15));  // the same factor
    }
    CHECK(i == units.size());
}
