// The trial database: schema and migrations, foreign files, the trial documents, liveness,
// recovery of interrupted trials, filters and the catalog.
#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <unistd.h>
#include <catch2/catch.hpp>

#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <thread>
#include <vector>

#include "core/range.hpp"
#include "db/catalog.hpp"
#include "db/database.hpp"
#include "db/pictures.hpp"
#include "db/trials.hpp"
#include "png_head.hpp"

using namespace siloflux;
using test::png_head;
namespace fs = std::filesystem;

namespace {
struct TempDir {
    fs::path path;
    TempDir() {
        char tmpl[] = "/tmp/siloflux-test-XXXXXX";
        path = ::mkdtemp(tmpl);
    }
    ~TempDir() {
        std::error_code ec;
        fs::remove_all(path, ec);
    }
    std::string file(const std::string& name) const { return (path / name).string(); }
};

std::int64_t count(db::Database& d, const std::string& sql) {
    return d.sql().execAndGet(sql).getInt64();
}
}  // namespace

TEST_CASE("a new database gets the current schema and the siloflux application id") {
    db::Database d(":memory:", db::OpenMode::create);
    CHECK(d.schema_version() == db::Database::current_schema_version());
    CHECK(d.sql().execAndGet("PRAGMA application_id").getInt() == db::Database::application_id);
    for (const char* t : {"grains", "apertures", "silos", "balances", "trials", "samples", "events",
                          "trial_stops", "recorders", "exclusions", "analyses", "raw_lines"})
        CHECK(d.sql().tableExists(t));
}

TEST_CASE("foreign, newer, missing and non-SQLite files are refused with the file named") {
    TempDir tmp;
    CHECK_THROWS_WITH(db::Database(tmp.file("none.db"), db::OpenMode::existing),
                      Catch::Contains("none.db"));
    CHECK_FALSE(fs::exists(tmp.file("none.db")));
    {
        std::ofstream f(tmp.file("text.db"));
        f << "this is not a database, just some text that is long enough to look like a header\n";
    }
    CHECK_THROWS_AS(db::Database(tmp.file("text.db"), db::OpenMode::existing), db::BadInput);
    {
        SQLite::Database other(tmp.file("other.db"), SQLite::OPEN_READWRITE | SQLite::OPEN_CREATE);
        other.exec("CREATE TABLE x (a)");
    }
    CHECK_THROWS_WITH(db::Database(tmp.file("other.db"), db::OpenMode::existing),
                      Catch::Contains("not a siloflux database"));
    {
        db::Database d(tmp.file("newer.db"), db::OpenMode::create);
        d.sql().exec("PRAGMA user_version=999");
    }
    CHECK_THROWS_WITH(db::Database(tmp.file("newer.db"), db::OpenMode::existing),
                      Catch::Contains("newer siloflux"));
}

TEST_CASE("an older file is upgraded on open") {
    TempDir tmp;
    {
        // An empty file stamped with the siloflux id at version 0: every migration applies.
        SQLite::Database raw(tmp.file("old.db"), SQLite::OPEN_READWRITE | SQLite::OPEN_CREATE);
        raw.exec("PRAGMA application_id=" + std::to_string(db::Database::application_id));
    }
    db::Database d(tmp.file("old.db"), db::OpenMode::existing);
    CHECK(d.schema_version() == db::Database::current_schema_version());
    CHECK(d.sql().tableExists("trials"));
}

TEST_CASE("a trial: start, samples, events and the stop, committed in batches") {
    db::Database d(":memory:", db::OpenMode::create);
    db::TrialStart s;
    s.source = db::TrialSource::simulation;
    s.fill_kg = 3.0;
    s.operator_name = "test";
    std::int64_t id = 0;
    {
        db::TrialWriter w(d, s, std::chrono::milliseconds(0));
        id = w.id();
        for (int i = 0; i < 50; ++i)
            w.add_sample({i, 0.1 * i, 1.7e9 + 0.1 * i, 1.5 * i, "g", i % 2 == 0, "raw"});
        w.add_event(1.0, "aperture_opened", "operator's mark");
        w.add_raw_line(2.0, "unknown", "\\xFF");
        w.finish({db::TrialStatus::complete, "duration reached", 50, 1});
    }
    auto t = db::find_trial(d, std::to_string(id));
    CHECK(t.status == db::TrialStatus::complete);
    CHECK(t.source == db::TrialSource::simulation);
    CHECK(t.samples == 50);
    CHECK(t.bad_lines == 1);
    CHECK(db::find_trial(d, t.uid).id == id);
    auto series = db::load_samples(d, id);
    REQUIRE(series.t_s.size() == 50);
    CHECK(series.value[49] == Approx(73.5));
    CHECK_FALSE(series.stable[49]);
    auto ev = db::load_events(d, id);
    REQUIRE(ev.size() == 1);
    CHECK(ev[0].kind == "aperture_opened");
    CHECK_THROWS_WITH(db::find_trial(d, "12345"), Catch::Contains("12345"));
}

TEST_CASE("a writer that is destroyed without finishing leaves a failed stop, with its samples") {
    db::Database d(":memory:", db::OpenMode::create);
    std::int64_t id = 0;
    try {
        db::TrialWriter w(d, {});
        id = w.id();
        w.add_sample({0, 0.0, 0.0, 1.0, "g", true, "x"});
        throw std::runtime_error("boom");
    } catch (const std::runtime_error&) {
    }
    auto t = db::find_trial(d, std::to_string(id));
    CHECK(t.status == db::TrialStatus::failed);
    CHECK(t.samples == 1);
}

TEST_CASE("liveness: a live recorder shows recording, a dead one interrupted, then recovered") {
    TempDir tmp;
    auto path = tmp.file("live.db");
    db::Database d(path, db::OpenMode::create);
    db::TrialWriter w(d, {});
    w.add_sample({0, 0.0, 0.0, 1.0, "g", true, "x"});
    w.commit();
    {
        db::Database reader(path, db::OpenMode::read_only);
        CHECK(db::find_trial(reader, std::to_string(w.id())).status == db::TrialStatus::recording);
    }
    // Pretend the recorder was another process that has died: a pid that cannot exist.
    d.sql().exec("UPDATE recorders SET pid = 999999999, heartbeat_unix_s = heartbeat_unix_s - 60");
    {
        db::Database reader(path, db::OpenMode::read_only);
        auto t = db::find_trial(reader, std::to_string(w.id()));
        CHECK(t.status == db::TrialStatus::interrupted);
        CHECK(count(reader, "SELECT count(*) FROM trial_stops") == 0);  // readers never write
    }
    {
        // The next command that opens the file to write records the recovery, at once.
        db::Database writer(path, db::OpenMode::existing);
        CHECK(count(writer, "SELECT count(*) FROM trial_stops") == 1);
        CHECK(count(writer, "SELECT count(*) FROM events WHERE kind = 'recovered'") == 1);
        CHECK(db::find_trial(writer, std::to_string(w.id())).status ==
              db::TrialStatus::interrupted);
        CHECK(db::recover_interrupted(writer) == 0);
    }
}

TEST_CASE("trial filters select by grain, diameter, ratio, source and exclusion") {
    db::Database d(":memory:", db::OpenMode::create);
    CHECK(db::load_paper_catalog(d) == 5 + 34 + 3);
    CHECK(db::load_paper_catalog(d) == 0);  // idempotent
    auto g1 = db::find_grain(d, "glass-2.10"), g2 = db::find_grain(d, "glass-0.55");
    auto a20 = db::find_aperture(d, "20"), a42 = db::find_aperture(d, "D42.0");
    auto add = [&](const db::Grain& g, const db::Aperture& a, db::TrialSource src) {
        db::TrialStart s;
        s.grain_id = g.id;
        s.aperture_id = a.id;
        s.source = src;
        db::TrialWriter w(d, s);
        w.finish({db::TrialStatus::complete, "", 0, 0});
        return w.id();
    };
    auto t1 = add(g1, a20, db::TrialSource::bench);
    add(g1, a42, db::TrialSource::simulation);
    add(g2, a20, db::TrialSource::bench);
    d.sql().exec("INSERT INTO exclusions VALUES (" + std::to_string(t1) + ", 'spilled', 'now')");
    auto n = [&](db::TrialFilter f) { return db::list_trials(d, f).size(); };
    db::TrialFilter f;
    CHECK(n(f) == 3);
    f.grain = "glass-2.10";
    CHECK(n(f) == 2);
    f = {};
    f.d_mm = 2.0;  // within the batch's std. deviation of 0.21 mm
    CHECK(n(f) == 2);
    f = {};
    f.D_min_mm = 30;
    CHECK(n(f) == 1);
    f = {};
    f.ratio_min = 15;  // 42/2.1 = 20 and 20/0.55 = 36
    CHECK(n(f) == 2);
    f = {};
    f.source = db::TrialSource::simulation;
    CHECK(n(f) == 1);
    // The names as stored, both ways, and nothing else taken for one.
    for (auto src : {db::TrialSource::bench, db::TrialSource::simulation, db::TrialSource::replay,
                     db::TrialSource::liggghts, db::TrialSource::import})
        CHECK(db::parse_source(db::to_string(src)) == src);
    CHECK(std::string(db::to_string(db::TrialSource::liggghts)) == "liggghts");
    CHECK_FALSE(db::parse_source("Bench").has_value());
    CHECK_FALSE(db::parse_status("done").has_value());
    CHECK(db::status_names() == "recording, complete, aborted, failed or interrupted");
    f = {};
    f.excluded_only = true;
    CHECK(n(f) == 1);
    f = {};
    f.include_excluded = false;
    CHECK(n(f) == 2);
}

TEST_CASE("catalog: bad values and unknown names are refused with the field named") {
    db::Database d(":memory:", db::OpenMode::create);
    db::load_paper_catalog(d);
    CHECK_THROWS_WITH(db::find_grain(d, "sand"), Catch::Contains("unknown grain 'sand'"));
    CHECK_THROWS_WITH(db::find_aperture(d, "11"), Catch::Contains("ambiguous"));
    CHECK(db::find_aperture(d, "D11.0-PMMA").D_mm == 11.0);
    CHECK_THROWS_WITH(db::find_aperture(d, "abc"), Catch::Contains("unknown aperture"));
    CHECK_THROWS_WITH(
        db::add_aperture(d, {0, "neg", "PMMA", -3.0, std::nullopt}),
        Catch::Contains("aperture D must be more than 0 and at most 5000 mm, not -3"));
    CHECK_THROWS_WITH(db::add_grain(d, {0, "glass-0.26", "glass", 0.26, 0.03, 2520, 0.61}),
                      Catch::Contains("exists already"));
    CHECK_THROWS_WITH(db::add_grain(d, {0, "x", "glass", 1.0, 0.1, 2500, 1.5}),
                      Catch::Contains("phi_cyl"));
    CHECK_THROWS_WITH(db::find_silo(d, "tank"), Catch::Contains("unknown silo"));
}

TEST_CASE("a file of the first schema (v1) with data is upgraded to the current one, data kept") {
    TempDir tmp;
    auto path = tmp.file("v1.db");
    {
        db::Database d(path, db::OpenMode::create);
        db::load_paper_catalog(d);
        db::TrialWriter w(d, {});
        w.add_sample({0, 0.0, 0.0, 1.0, "g", true, "x"});
        w.finish({db::TrialStatus::complete, "", 1, 0});
        // Back to what the first release wrote: no plan table, none of the copies' columns,
        // user_version 1.
        d.sql().exec(
            "DROP INDEX trials_source_digest; ALTER TABLE trials DROP COLUMN source_digest; "
            "ALTER TABLE trials DROP COLUMN copy_json; "
            "DROP TABLE trial_pictures; DROP TABLE plan; DROP TABLE deleted_trials; DROP INDEX "
            "trials_copy_of; "
            "ALTER TABLE trials DROP COLUMN copy_kind; ALTER TABLE trials DROP COLUMN "
            "copy_of_uid; ALTER TABLE trials DROP COLUMN time_scale; PRAGMA user_version=1;");
    }
    db::Database d(path, db::OpenMode::existing);
    CHECK(d.schema_version() == db::Database::current_schema_version());
    CHECK(d.sql().tableExists("plan"));
    CHECK(d.sql().tableExists("deleted_trials"));
    CHECK(d.sql().tableExists("trial_pictures"));
    CHECK(db::find_trial(d, "1").status == db::TrialStatus::complete);  // read with the new columns
    CHECK(count(d, "SELECT count(*) FROM samples") == 1);
    CHECK(count(d, "SELECT count(*) FROM grains") == 5);
}

TEST_CASE("exclusions, deletion and the plan, and a deleted trial's id never given again") {
    db::Database d(":memory:", db::OpenMode::create);
    db::load_paper_catalog(d);
    auto g = db::find_grain(d, "glass-1.15");
    auto a20 = db::find_aperture(d, "D20.0"), a30 = db::find_aperture(d, "D30.0");
    auto add = [&](const db::Aperture& a, db::TrialStatus status) {
        db::TrialStart s;
        s.grain_id = g.id;
        s.aperture_id = a.id;
        db::TrialWriter w(d, s);
        w.add_sample({0, 0.0, 0.0, 1.0, "g", true, "x"});
        w.finish({status, "", 1, 0});
        return w.id();
    };
    auto t1 = add(a20, db::TrialStatus::complete);
    add(a20, db::TrialStatus::complete);
    add(a20, db::TrialStatus::aborted);  // not a good trial
    auto t4 = add(a30, db::TrialStatus::complete);
    db::set_plan(d, g.id, a20.id, 3);
    db::set_plan(d, g.id, db::find_aperture(d, "D42.0").id, 2);
    db::exclude_trial(d, t1, "spilled");
    CHECK_THROWS_WITH(db::exclude_trial(d, t1, ""), Catch::Contains("reason"));
    // (What the plan's pairs have of good trials is the campaign's count: test_report.)
    auto plan = db::list_plan(d);
    REQUIRE(plan.size() == 2);
    CHECK(plan[0].aperture == "D20.0");
    CHECK(plan[0].repeats == 3);
    CHECK(plan[1].aperture == "D42.0");
    CHECK(db::find_trial(d, std::to_string(t1)).excluded);
    db::include_trial(d, t1);
    CHECK_FALSE(db::find_trial(d, std::to_string(t1)).excluded);
    CHECK_THROWS_WITH(db::include_trial(d, t1), Catch::Contains("not excluded"));
    // The newest trial deleted: its id is not given to the next trial (SQLite's rowid would).
    REQUIRE(t4 == 4);
    db::delete_trial(d, t4);
    CHECK_THROWS_AS(db::find_trial(d, std::to_string(t4)), siloflux::NotFound);
    CHECK(count(d, "SELECT count(*) FROM samples WHERE trial_id = " + std::to_string(t4)) == 0);
    CHECK(count(d, "SELECT count(*) FROM deleted_trials WHERE id = 4") == 1);
    CHECK(add(a30, db::TrialStatus::complete) == 5);
    CHECK_THROWS_WITH(db::set_plan(d, g.id, a20.id, 0), Catch::Contains("repeats"));
}

TEST_CASE("processes racing to create or poll for a new database all open it whole") {
    // Two campaign runs started together, or a reader polling for the file a writer is about
    // to create: each must see no file or a complete database. When the database was created in
    // place, 2, 5 and 4 of these 240 opens failed in 3 runs ("database is locked", "disk I/O
    // error"); built aside and renamed into place, none has in 10 runs.
    TempDir tmp;
    const std::string path = tmp.file("race.db");
    for (int round = 0; round < 60; ++round) {
        for (const char* s : {"", "-wal", "-shm"}) fs::remove(path + s);
        std::vector<std::string> errors(4);
        std::vector<std::thread> openers;
        for (std::size_t k = 0; k < errors.size(); ++k)
            openers.emplace_back([&, k] {
                try {
                    if (k % 2 == 1)  // a poller: waits for the file, then opens what is there
                        while (!fs::exists(path)) std::this_thread::yield();
                    db::Database d(path,
                                   k % 2 == 1 ? db::OpenMode::existing : db::OpenMode::create);
                    if (d.schema_version() != db::Database::current_schema_version())
                        errors[k] = "schema version " + std::to_string(d.schema_version());
                } catch (const std::exception& e) {
                    errors[k] = e.what();
                }
            });
        for (auto& t : openers) t.join();
        for (const auto& e : errors) {
            INFO("round " << round);
            CHECK(e.empty());
            if (!e.empty()) WARN(e);
        }
    }
    std::size_t left = 0;  // no temporary file is left behind
    for (const auto& f : fs::directory_iterator(tmp.path))
        left += f.path().filename().string().find(".creating-") != std::string::npos;
    CHECK(left == 0);
}

TEST_CASE("rigs registering the same balance and catalog rows at once all get them, once each") {
    // Four connections (as four processes) register the same 100 balances and grains in the
    // same order, all at once. A select-then-insert lets two of them see "missing" and insert
    // both: one fails with "UNIQUE constraint failed". Insert-or-ignore, then select, cannot.
    TempDir tmp;
    const std::string path = tmp.file("rigs.db");
    { db::Database create(path, db::OpenMode::create); }
    std::vector<std::string> errors(4);
    std::vector<std::vector<std::int64_t>> ids(4);
    std::vector<std::thread> rigs;
    for (std::size_t k = 0; k < errors.size(); ++k)
        rigs.emplace_back([&, k] {
            try {
                db::Database d(path, db::OpenMode::existing);
                for (int i = 0; i < 100; ++i) {
                    ids[k].push_back(db::ensure_balance(d, "EX602", "SN-" + std::to_string(i),
                                                        std::nullopt, 0.01));
                    auto g = db::ensure_grain(
                        d, {0, "sim-" + std::to_string(i), "DEM", 2.0, {}, 2500.0, {}});
                    if (g.d_mm != 2.0) errors[k] = "grain d " + std::to_string(g.d_mm);
                }
            } catch (const std::exception& e) {
                errors[k] = e.what();
            }
        });
    for (auto& t : rigs) t.join();
    for (const auto& e : errors) CHECK(e.empty());
    for (std::size_t k = 1; k < ids.size(); ++k) CHECK(ids[k] == ids[0]);  // the same rows
    db::Database d(path, db::OpenMode::existing);
    CHECK(count(d, "SELECT count(*) FROM balances") == 100);
    CHECK(count(d, "SELECT count(*) FROM grains") == 100);
    // An entry of that name with other values is returned as it is: the caller compares.
    CHECK(db::ensure_grain(d, {0, "sim-1", "DEM", 3.0, {}, 2500.0, {}}).d_mm == 2.0);
}

TEST_CASE("a trial's pictures: stored all or none, listed in order, read back byte for byte") {
    db::Database d(":memory:", db::OpenMode::create);
    db::TrialWriter w(d, {});
    w.finish({db::TrialStatus::complete, "", 0, 0});
    const auto id = w.id();
    CHECK(db::list_trial_pictures(d, id).empty());
    const std::string a = png_head(1004, 700, std::string("\0\x01\xff", 3)), b = png_head(300, 20);
    db::store_trial_pictures(d, id,
                             {{"slice_opening", "at the opening", 0.0, a},
                              {"slice-end", "at the end", std::nullopt, b}});
    auto list = db::list_trial_pictures(d, id);
    REQUIRE(list.size() == 2);
    CHECK(list[0].name == "slice_opening");
    CHECK(list[0].caption == "at the opening");
    CHECK(list[0].t_s == 0.0);
    CHECK(list[0].width_px == 1004);
    CHECK(list[0].height_px == 700);
    CHECK(list[0].png.empty());  // the list carries no bytes
    CHECK(list[1].name == "slice-end");
    CHECK_FALSE(list[1].t_s.has_value());
    CHECK(list[1].width_px == 300);
    auto one = db::load_trial_picture(d, id, "slice_opening");
    REQUIRE(one.has_value());
    CHECK(one->png == a);  // with its NUL and 0xff bytes
    CHECK_FALSE(db::load_trial_picture(d, id, "slice_mid").has_value());
    CHECK(db::trial_pictures_bytes(d, id) == static_cast<std::int64_t>(a.size() + b.size()));

    // Refused, naming what is wrong, and nothing of the batch stored: a bad name, bytes that are
    // not a PNG, a name already stored, an unknown trial.
    auto refused = [&](const std::vector<db::TrialPicture>& pics, std::int64_t trial,
                       const std::string& says) {
        try {
            db::store_trial_pictures(d, trial, pics);
            FAIL("stored: " << says);
        } catch (const siloflux::InputError& e) {
            CHECK_THAT(e.what(), Catch::Contains(says));
        }
        CHECK(db::list_trial_pictures(d, id).size() == 2);
    };
    refused({{"fine", "", 1.0, b}, {"Slice Mid", "", 1.0, b}}, id, "not 'Slice Mid'");
    refused({{"fine", "", 1.0, b}, {"_x", "", 1.0, b}}, id, "not '_x'");
    refused({{"fine", "", 1.0, b}, {"mid", "", 1.0, "GIF89a...................................."}},
            id, "picture mid of trial 1 is not a PNG");
    refused({{"fine", "", 1.0, b}, {"slice-end", "", 1.0, b}}, id,
            "already has a picture named slice-end");
    refused({{"fine", "", 1.0, b}}, 99, "no trial 99");
    CHECK_FALSE(db::load_trial_picture(d, id, "fine").has_value());

    // Deleting the trial deletes its pictures.
    db::delete_trial(d, id);
    CHECK(count(d, "SELECT count(*) FROM trial_pictures") == 0);
}

TEST_CASE("files of schema v2 and v4 with a trial are upgraded, data kept, the digest added") {
    TempDir tmp;
    for (int version : {2, 4}) {
        INFO("v" << version);
        auto path = tmp.file("v" + std::to_string(version) + ".db");
        {
            db::Database d(path, db::OpenMode::create);
            db::TrialWriter w(d, {});
            w.add_sample({0, 0.0, 0.0, 1.0, "g", true, "x"});
            w.finish({db::TrialStatus::complete, "", 1, 0});
            d.sql().exec(
                "DROP INDEX trials_source_digest; ALTER TABLE trials DROP COLUMN source_digest; "
                "ALTER TABLE trials DROP COLUMN copy_json; "
                "PRAGMA user_version=4;");
            if (version == 2)  // before the copies' columns and the pictures
                d.sql().exec(
                    "DROP TABLE trial_pictures; DROP TABLE deleted_trials; DROP INDEX "
                    "trials_copy_of; ALTER TABLE trials DROP COLUMN copy_kind; ALTER TABLE "
                    "trials DROP COLUMN copy_of_uid; ALTER TABLE trials DROP COLUMN time_scale; "
                    "PRAGMA user_version=2;");
        }
        db::Database d(path, db::OpenMode::existing);
        CHECK(d.schema_version() == db::Database::current_schema_version());
        CHECK(db::find_trial(d, "1").status == db::TrialStatus::complete);
        CHECK(count(d, "SELECT count(*) FROM samples") == 1);
        CHECK(db::trials_with_digest(d, "abc").empty());
        db::TrialStart s;
        s.source_digest = "abc";
        db::TrialWriter w(d, s);
        w.finish({db::TrialStatus::complete, "", 0, 0});
        CHECK(db::trials_with_digest(d, "abc") == std::vector<std::int64_t>{w.id()});
    }
}

TEST_CASE("a file of schema v3 with a trial is upgraded: the pictures' table added, data kept") {
    TempDir tmp;
    auto path = tmp.file("v3.db");
    {
        db::Database d(path, db::OpenMode::create);
        db::TrialWriter w(d, {});
        w.add_sample({0, 0.0, 0.0, 1.0, "g", true, "x"});
        w.finish({db::TrialStatus::complete, "", 1, 0});
        d.sql().exec(
            "DROP INDEX trials_source_digest; ALTER TABLE trials DROP COLUMN source_digest; "
            "ALTER TABLE trials DROP COLUMN copy_json; "
            "DROP TABLE trial_pictures; PRAGMA user_version=3;");
    }
    db::Database d(path, db::OpenMode::existing);
    CHECK(d.schema_version() == db::Database::current_schema_version());
    CHECK(db::list_trial_pictures(d, 1).empty());
    db::store_trial_pictures(d, 1, {{"p", "", std::nullopt, png_head(2, 2)}});
    CHECK(db::list_trial_pictures(d, 1).size() == 1);
    CHECK(count(d, "SELECT count(*) FROM samples") == 1);
}

TEST_CASE("a range states the bounds its check uses, and refuses NaN") {
    using siloflux::Range;
    struct Case {
        Range r;
        double in, out;  // a value just inside and one just outside, at the bound that differs
        const char* text;
    };
    for (const auto& c : std::vector<Case>{
             {Range::closed(0, 1), 0.0, -1e-12, "0 to 1"},
             {Range::above(0, 60, "s"), 1e-12, 0.0, "more than 0 and at most 60 s"},
             {Range::below(0, 100, "g"), 0.0, 100.0, "at least 0 and less than 100 g"},
             {Range::open(0, 5, "s"), 4.999, 5.0, "more than 0 and less than 5 s"},
         }) {
        INFO(c.text);
        CHECK(c.r.contains(c.in));
        CHECK_FALSE(c.r.contains(c.out));
        CHECK_FALSE(c.r.contains(std::numeric_limits<double>::quiet_NaN()));
        CHECK(c.r.text() == c.text);
    }
    CHECK(Range::above(0, 3600, "s").refusal("--discharge-s", 0) ==
          "--discharge-s must be more than 0 and at most 3600 s, not 0");
    CHECK(Range::closed(-40, 60, "°C").refusal("--temperature-c", -500) ==
          "--temperature-c must be -40 to 60 °C, not -500");
}

TEST_CASE("an empty catalog's refusal names the commands that fill it, which exist") {
    db::Database d(":memory:", db::OpenMode::create);
    for (const auto& [kind, find] : std::vector<std::pair<std::string, std::function<void()>>>{
             {"grain", [&] { db::find_grain(d, "sand"); }},
             {"aperture", [&] { db::find_aperture(d, "D9"); }},
             {"silo", [&] { db::find_silo(d, "tank"); }}}) {
        try {
            find();
            FAIL("found in an empty catalog");
        } catch (const db::BadInput& e) {
            const std::string m = e.what();
            INFO(m);
            CHECK(m.find("siloflux catalog load-paper") != std::string::npos);
            CHECK(m.find("siloflux catalog " + kind + " NAME") != std::string::npos);
            CHECK(m.find("catalog add") == std::string::npos);
        }
    }
}

TEST_CASE("a network filesystem is told by its statfs type, and a local database opens as before") {
    // The kernel's magic numbers (linux/magic.h, fs/smb/client): what `stat -f -c %t` prints.
    CHECK(db::network_filesystem_name(0x6969) == "NFS");
    CHECK(db::network_filesystem_name(0xFF534D42L) == "CIFS/SMB");
    CHECK(db::network_filesystem_name(0xFE534D42L) == "SMB2");
    CHECK(db::network_filesystem_name(0x65735546) ==
          "FUSE (sshfs, a network drive or a cloud folder)");
    CHECK(db::network_filesystem_name(0x01021997) == "9p");
    for (long local : {0xEF53L, 0x01021994L /* tmpfs */, 0x58465342L /* xfs */,
                       0x9123683EL /* btrfs */, 0x794C7630L /* overlayfs */})
        CHECK_FALSE(db::network_filesystem_name(local));
    // This machine's temporary folder is a local disk (or tmpfs): opened for writing as ever.
    TempDir tmp;
    INFO("statfs type of " << tmp.path);
    REQUIRE_FALSE(db::network_filesystem_of(tmp.path.string()));
    db::Database d(tmp.file("local.db"), db::OpenMode::create);
    CHECK(d.schema_version() == db::Database::current_schema_version());
    // (A real NFS or SMB mount is not available to the tests: the refusal's path is the check
    // above, joined to Database's open by network_filesystem_of.)
}
