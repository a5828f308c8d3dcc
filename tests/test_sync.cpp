// Merging databases by trial uid (db::merge_trials, `siloflux sync`): a rig's database into the
// lab's, the tasks of a Slurm array into one; every document kept, nothing invented, and what
// cannot be kept whole refused by name.
#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <unistd.h>
#include <catch2/catch.hpp>

#include <filesystem>

#include "db/analyses.hpp"
#include "db/catalog.hpp"
#include "db/database.hpp"
#include "db/merge.hpp"
#include "db/pictures.hpp"
#include "db/trials.hpp"
#include "png_head.hpp"

using namespace siloflux;
namespace fs = std::filesystem;
using State = db::MergedTrial::State;

namespace {

struct TempDir {
    fs::path path;
    TempDir() {
        char tmpl[] = "/tmp/siloflux-sync-XXXXXX";
        path = ::mkdtemp(tmpl);
    }
    ~TempDir() {
        std::error_code ec;
        fs::remove_all(path, ec);
    }
    std::string file(const std::string& name) const { return (path / name).string(); }
};

std::string fmt_raw(int i) { return "     " + std::to_string(2.5 * i) + " g  "; }

// A finished trial of `n` samples on grain `grain` (added to the catalog with diameter d_mm if
// missing), with an event, a raw line, an analysis record and a picture.
std::int64_t add_trial(db::Database& d, const std::string& grain, double d_mm, int n,
                       bool finish = true) {
    db::Grain g;
    g.name = grain;
    g.d_mm = d_mm;
    g.rho_kg_m3 = 2500;
    db::TrialStart s;
    s.source = db::TrialSource::bench;
    s.grain_id = db::ensure_grain(d, g).id;
    s.balance_id = db::ensure_balance(d, "EX602", "8033", 620, 0.01);
    s.fill_kg = 2.0;
    s.operator_name = "rig 1";
    db::TrialWriter w(d, s, std::chrono::milliseconds(0));
    for (int i = 0; i < n; ++i)
        w.add_sample({i, 0.1 * i, 1.7e9 + 0.1 * i, 2.5 * i, "g", true, fmt_raw(i)});
    w.add_event(0.5, "aperture_opened", "mark");
    w.add_raw_line(0.7, "unknown", "ES");
    w.commit();
    const auto id = w.id();
    if (!finish) return id;  // (the writer's destructor would stop it: the caller keeps it open)
    w.finish({db::TrialStatus::complete, "drained", n, 1});
    db::store_analysis_record(
        d, {0, db::AnalysisScope::trial, id, "flux", "3", "{}", R"({"Q_kg_s":0.25})", ""});
    db::store_trial_pictures(d, id, {{"slice_end", "at the end", 1.0, test::png_head(2, 2)}});
    return id;
}

std::int64_t count(db::Database& d, const std::string& sql) {
    return d.sql().execAndGet(sql).getInt64();
}

// Every row of a trial's documents and records, as text, ids left out: equal for the same trial
// in two databases.
std::string trial_rows(db::Database& d, std::int64_t id) {
    std::string out;
    auto rows = [&](const std::string& q) {
        SQLite::Statement st(d.sql(), q);
        st.bind(1, id);
        while (st.executeStep()) {
            for (int c = 0; c < st.getColumnCount(); ++c) out += st.getColumn(c).getString() + "|";
            out += "\n";
        }
    };
    rows(
        "SELECT t.uid, t.created_utc, t.source, g.name, g.d_mm, b.serial, t.fill_kg, t.operator, "
        "t.siloflux_version FROM trials t LEFT JOIN grains g ON g.id = t.grain_id LEFT JOIN "
        "balances b ON b.id = t.balance_id WHERE t.id = ?");
    rows(
        "SELECT seq, t_s, wall_unix_s, value, unit, stable, raw FROM samples WHERE trial_id = ? "
        "ORDER BY seq");
    rows("SELECT t_s, kind, raw FROM raw_lines WHERE trial_id = ? ORDER BY rowid");
    rows("SELECT t_s, kind, note, created_utc FROM events WHERE trial_id = ? ORDER BY id");
    rows(
        "SELECT stopped_utc, status, reason, sample_count, bad_line_count FROM trial_stops WHERE "
        "trial_id = ?");
    rows(
        "SELECT method, version, results_json, created_utc FROM analyses WHERE trial_id = ? "
        "ORDER BY id");
    rows("SELECT name, caption, hex(data), created_utc FROM trial_pictures WHERE trial_id = ?");
    return out;
}

}  // namespace

TEST_CASE(
    "sync: a rig's trials go into the lab's database whole, as the same trials, and "
    "again add nothing") {
    TempDir tmp;
    db::Database rig(tmp.file("rig.db"), db::OpenMode::create);
    const auto a = add_trial(rig, "glass-2.10", 2.10, 300);
    const auto b = add_trial(rig, "glass-1.15", 1.15, 40);
    db::Database lab(tmp.file("lab.db"), db::OpenMode::create);
    // The lab has a trial of its own, and has deleted one: new ids come after both.
    add_trial(lab, "glass-2.10", 2.10, 5);
    const auto gone = add_trial(lab, "glass-2.10", 2.10, 5);
    db::delete_trial(lab, gone);

    auto m = db::merge_trials(lab, tmp.file("rig.db"));
    REQUIRE(m.size() == 2);
    for (const auto& t : m) {
        INFO(t.message);
        CHECK(t.state == State::inserted);
        REQUIRE(t.into_id);
        CHECK(*t.into_id > gone);  // never a deleted trial's id
    }
    CHECK(m[0].uid == db::find_trial(rig, std::to_string(a)).uid);
    CHECK(trial_rows(lab, *m[0].into_id) == trial_rows(rig, a));
    CHECK(trial_rows(lab, *m[1].into_id) == trial_rows(rig, b));
    CHECK(db::find_trial(lab, m[0].uid).copy_kind == std::nullopt);  // an original, not a copy
    CHECK(count(lab, "SELECT count(*) FROM grains WHERE name = 'glass-2.10'") == 1);
    CHECK(count(lab, "SELECT count(*) FROM grains WHERE name = 'glass-1.15'") == 1);

    // Again: every trial is there, identical; not one row more.
    const auto rows = count(lab,
                            "SELECT (SELECT count(*) FROM samples) + (SELECT count(*) FROM "
                            "analyses) + (SELECT count(*) FROM trials)");
    for (const auto& t : db::merge_trials(lab, tmp.file("rig.db")))
        CHECK(t.state == State::identical);
    CHECK(count(lab,
                "SELECT (SELECT count(*) FROM samples) + (SELECT count(*) FROM analyses) + "
                "(SELECT count(*) FROM trials)") == rows);

    // The rig analyses a trial again and excludes the other: the lab's copies gain the records.
    db::store_analysis_record(
        rig, {0, db::AnalysisScope::trial, a, "flux", "3", "{}", R"({"Q_kg_s":0.26})", ""});
    db::exclude_trial(rig, b, "the funnel jammed");
    m = db::merge_trials(lab, tmp.file("rig.db"));
    CHECK(m[0].state == State::updated);
    CHECK(m[0].records_added == 1);
    CHECK(m[1].state == State::updated);
    CHECK(m[1].records_added == 1);
    CHECK(db::find_trial(lab, m[1].uid).excluded);
    CHECK(trial_rows(lab, *m[0].into_id) == trial_rows(rig, a));
}

TEST_CASE("sync refuses what it cannot keep whole, and says why, trial by trial") {
    TempDir tmp;
    db::Database rig(tmp.file("rig.db"), db::OpenMode::create);
    add_trial(rig, "glass-2.10", 2.10, 30);
    add_trial(rig, "steel-3", 3.0, 30);
    {
        // A trial the rig is still recording: left for the next sync.
        db::TrialWriter open(rig, {}, std::chrono::milliseconds(0));
        open.add_sample({0, 0, 1.7e9, 0, "g", true, "0 g"});
        open.commit();
        db::Database lab(tmp.file("lab.db"), db::OpenMode::create);
        // The lab calls another batch glass-2.10: its trial is refused, naming the field.
        db::Grain g;
        g.name = "glass-2.10";
        g.d_mm = 2.0;
        db::add_grain(lab, g);
        auto m = db::merge_trials(lab, tmp.file("rig.db"));
        REQUIRE(m.size() == 3);
        CHECK(m[0].state == State::refused);
        CHECK_THAT(m[0].message, Catch::Contains("grain glass-2.10") && Catch::Contains("d_mm") &&
                                     Catch::Contains("2.0 here and 2.1 there"));
        CHECK(m[1].state == State::inserted);  // the other trial is not held back
        CHECK(m[2].state == State::skipped);
        CHECK_THAT(m[2].message, Catch::Contains("still being recorded"));
        CHECK(count(lab, "SELECT count(*) FROM trials") == 1);
        open.finish({db::TrialStatus::complete, "", 1, 0});
    }
    db::Database lab(tmp.file("lab.db"), db::OpenMode::existing);
    // The same uid with other documents (samples changed by hand): refused, both left as they are.
    rig.sql().exec("UPDATE samples SET value = value + 1 WHERE trial_id = 2 AND seq = 3");
    auto m = db::merge_trials(lab, tmp.file("rig.db"));
    CHECK(m[1].state == State::refused);
    CHECK_THAT(m[1].message, Catch::Contains("same uid and other documents"));
    CHECK(m[2].state == State::inserted);  // the trial that was being recorded, now ended

    // A trial deleted from the lab is not brought back.
    db::delete_trial(lab, *m[2].into_id);
    m = db::merge_trials(lab, tmp.file("rig.db"));
    CHECK(m[2].state == State::skipped);
    CHECK_THAT(m[2].message, Catch::Contains("deleted from this database"));

    // Not a siloflux database, the same file, a missing file: refused before anything is done.
    {
        SQLite::Database other(tmp.file("other.db"), SQLite::OPEN_READWRITE | SQLite::OPEN_CREATE);
        other.exec("CREATE TABLE x (a)");
    }
    CHECK_THROWS_WITH(db::merge_trials(lab, tmp.file("other.db")),
                      Catch::Contains("not a siloflux database"));
    CHECK_THROWS_WITH(db::merge_trials(lab, tmp.file("lab.db")),
                      Catch::Contains("the database it would be merged into"));
    CHECK_THROWS_AS(db::merge_trials(lab, tmp.file("none.db")), db::BadInput);
    CHECK_FALSE(fs::exists(tmp.file("none.db")));
}

TEST_CASE("sync: two samples swapped under one uid is another trial, though every sum agrees") {
    TempDir tmp;
    db::Database rig(tmp.file("rig.db"), db::OpenMode::create);
    add_trial(rig, "glass-2.10", 2.10, 30);
    db::Database lab(tmp.file("lab.db"), db::OpenMode::create);
    REQUIRE(db::merge_trials(lab, tmp.file("rig.db"))[0].state == State::inserted);
    // The values of seq 3 and 4 traded: counts and totals unchanged, two rows different.
    rig.sql().exec(
        "UPDATE samples SET value = CASE seq WHEN 3 THEN 10.0 ELSE 7.5 END WHERE seq "
        "IN (3, 4)");
    auto m = db::merge_trials(lab, tmp.file("rig.db"));
    REQUIRE(m.size() == 1);
    CHECK(m[0].state == State::refused);
    CHECK_THAT(m[0].message, Catch::Contains("4 sample rows differ"));
}
