// A copy keeps everything: trials of every source and status exported (CSV and JSON) and
// imported, in-process through pipeline/trial_import, then every column of every table compared,
// original against copy, ids and the copy's own fields aside; the same after a replay. And the
// same bytes imported once.
#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <fmt/format.h>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <fstream>
#include <map>
#include <set>

#include "daq/ohaus_protocol.hpp"
#include "db/analyses.hpp"
#include "db/catalog.hpp"
#include "db/pictures.hpp"
#include "db/trials.hpp"
#include "pipeline/errors.hpp"
#include "pipeline/trial_copy.hpp"
#include "pipeline/trial_export.hpp"
#include "pipeline/trial_import.hpp"
#include "png_head.hpp"
#include "process.hpp"

using namespace siloflux;

namespace {

using Row = std::map<std::string, std::string>;

// Every row of `table` for one trial, each column as text (reals to the last digit, blobs as
// their bytes, NULL apart from ''), without the columns in `aside`; catalog ids as the entry's
// name, so that two databases compare.
std::vector<Row> table_rows(db::Database& d, const std::string& table, const char* key,
                            std::int64_t id, const std::set<std::string>& aside) {
    SQLite::Statement q(d.sql(), fmt::format("SELECT * FROM {} WHERE {} = ? ORDER BY {}", table,
                                             key, table == "samples" ? "seq" : "rowid"));
    q.bind(1, id);
    std::vector<Row> out;
    while (q.executeStep()) {
        Row r;
        for (int c = 0; c < q.getColumnCount(); ++c) {
            const std::string name = q.getColumnName(c);
            if (aside.count(name)) continue;
            const auto col = q.getColumn(c);
            std::string v;
            if (col.isNull()) {
                v = "NULL";
            } else if (col.isFloat()) {
                v = fmt::format("{}", col.getDouble());
            } else if (col.isBlob()) {
                v = std::string(static_cast<const char*>(col.getBlob()),
                                static_cast<std::size_t>(col.getBytes()));
            } else {
                v = col.getString();
            }
            static const std::map<std::string, std::string> names = {
                {"grain_id", "SELECT name FROM grains WHERE id = ?"},
                {"aperture_id", "SELECT name FROM apertures WHERE id = ?"},
                {"silo_id", "SELECT name FROM silos WHERE id = ?"},
                {"balance_id", "SELECT model || ' ' || serial FROM balances WHERE id = ?"}};
            if (auto it = names.find(name); it != names.end() && !col.isNull()) {
                SQLite::Statement n(d.sql(), it->second);
                n.bind(1, col.getInt64());
                REQUIRE(n.executeStep());
                v = n.getColumn(0).getString();
            }
            r[name] = v;
        }
        out.push_back(std::move(r));
    }
    return out;
}

// The copy's own fields: its ids, its uid, what it is a copy of, where its bytes came from.
const std::set<std::string> copy_fields = {
    "id",          "trial_id",   "uid",           "parent_trial_id", "copy_kind",
    "copy_of_uid", "time_scale", "source_digest", "copy_json"};

struct Table {
    const char* name;
    const char* key;
};
const Table tables[] = {
    {"trials", "id"},         {"samples", "trial_id"},       {"raw_lines", "trial_id"},
    {"events", "trial_id"},   {"trial_stops", "trial_id"},   {"exclusions", "trial_id"},
    {"analyses", "trial_id"}, {"trial_pictures", "trial_id"}};
// (Not `recorders`: the process that wrote a trial, its pid and heartbeat, is the copy's own.)

void check_same(db::Database& a, std::int64_t original, db::Database& b, std::int64_t copy,
                const std::set<std::string>& aside = copy_fields) {
    for (const auto& t : tables) {
        INFO("table " << t.name);
        CHECK(table_rows(b, t.name, t.key, copy, aside) ==
              table_rows(a, t.name, t.key, original, aside));
    }
}

struct Made {
    std::int64_t id;
    db::TrialStatus status;
};

// One trial of each source and status, with every document a trial can have.
std::vector<Made> make_trials(db::Database& d) {
    db::load_paper_catalog(d);
    const std::string png = test::png_head(40, 20);
    std::vector<Made> out;
    const std::vector<std::pair<db::TrialSource, db::TrialStatus>> kinds = {
        {db::TrialSource::bench, db::TrialStatus::complete},
        {db::TrialSource::simulation, db::TrialStatus::aborted},
        {db::TrialSource::replay, db::TrialStatus::failed},
        {db::TrialSource::liggghts, db::TrialStatus::interrupted},
        {db::TrialSource::import, db::TrialStatus::complete}};
    int k = 0;
    for (const auto& [source, status] : kinds) {
        db::TrialStart s;
        s.source = source;
        s.grain_id = db::find_grain(d, "glass-1.15").id;
        s.aperture_id = db::find_aperture(d, "D20.0").id;
        s.silo_id = db::find_silo(d, "steel-102").id;
        s.balance_id = db::ensure_balance(d, "EX602", "8033" + std::to_string(k), 620.0, 0.01);
        s.fill_kg = 3.25 + k;
        s.tare_g = 412.5;
        s.drop_height_mm = 120;
        s.temperature_c = 21.5;
        s.humidity_pct = 40;
        s.operator_name = "O'Brien";
        s.notes = fmt::format("batch {}, dried 24 h, \"as usual\"", k);
        s.command = "siloflux acquire --port /dev/ttyUSB0";
        s.settings_json = R"({"baud":9600,"mode":"continuous"})";
        if (source == db::TrialSource::simulation) {
            s.scenario_json = R"({"engine":"dem","seed":7})";
            s.seed = 7;
        }
        if (source == db::TrialSource::replay) {
            s.copy_kind = db::CopyKind::replay;
            s.copy_of_uid = "0123456789abcdef";
            s.time_scale = 2.0;
        }
        db::TrialWriter w(d, s, std::chrono::hours(1));
        for (int i = 0; i < 30; ++i) {
            const double t = 0.1 * i + 1e-9 * k, v = 100.0 + 12.5 * i;
            auto line = daq::ohaus::format_weight_line(v, "g", i != 3, 2);
            w.add_sample(
                {i, t, 1.8e9 + t + 0.000123, v, "g", i != 3, daq::ohaus::escape_raw(line)});
        }
        w.add_raw_line(0.25, "header", "Explorer EX602");
        w.add_event(0.05, "recording_started", "");
        w.add_event(0.4, "aperture_opened", "operator's mark, comma");
        w.add_event(std::nullopt, "mark", "no time");
        w.finish({status, fmt::format("stopped: {}", db::to_string(status)), 30, 1});
        db::store_analysis_record(
            d, {0, db::AnalysisScope::trial, w.id(), "flux", "3", R"({"window_kg":[0.5,1.5]})",
                R"({"Q_kg_s":0.0125,"trial_id_seen":"x"})", ""});
        db::store_trial_pictures(d, w.id(), {{"slice_mid", "mid-discharge", 0.5, png}});
        if (k % 2 == 1) db::exclude_trial(d, w.id(), "a wet batch");
        out.push_back({w.id(), status});
        ++k;
    }
    return out;
}

}  // namespace

TEST_CASE("an export imported keeps every column of every table: each source and status") {
    test::TempDir dir;
    db::Database a(dir.file("a.db"), db::OpenMode::create);
    const auto made = make_trials(a);
    const auto summaries = db::list_trials(a);
    REQUIRE(summaries.size() == made.size());
    for (auto format : {pipeline::ExportFormat::csv, pipeline::ExportFormat::json}) {
        const bool csv = format == pipeline::ExportFormat::csv;
        INFO((csv ? "csv" : "json"));
        const std::string file = dir.file(csv ? "all.csv" : "all.json");
        pipeline::write_file_atomically(file, pipeline::export_trials(a, summaries, format, true));
        const std::string b_path = dir.file(csv ? "b-csv.db" : "b-json.db");
        {
            db::Database b(b_path, db::OpenMode::create);
            db::load_paper_catalog(b);
        }
        pipeline::ImportOptions o;
        o.file = file;
        o.db_path = b_path;
        o.command = "siloflux import";
        const auto results = pipeline::import_file(o);
        REQUIRE(results.size() == made.size());
        db::Database b(b_path, db::OpenMode::existing);
        for (std::size_t k = 0; k < made.size(); ++k) {
            INFO("trial " << made[k].id);
            CHECK(results[k].whole);
            check_same(a, made[k].id, b, results[k].trial_id);
            const auto copy = db::find_trial(b, std::to_string(results[k].trial_id));
            CHECK(copy.status == made[k].status);           // aborted stays aborted
            CHECK(copy.excluded == (k % 2 == 1));           // excluded stays excluded
            CHECK(copy.copy_kind == db::CopyKind::import);  // and it is marked a copy
            CHECK(copy.copy_of_uid == summaries[k].discharge_uid());
            CHECK(copy.time_scale == (k == 2 ? 2.0 : 1.0));
            CHECK(results[k].analyses == 1);
        }
        // The same file again: refused, naming the trials it went to; nothing added.
        const auto before = db::list_trials(b).size();
        try {
            pipeline::import_file(o);
            FAIL("a second import of the same bytes was taken");
        } catch (const pipeline::BadInput& e) {
            CHECK_THAT(e.what(),
                       Catch::Contains(fmt::format("already imported as trials {}, {}",
                                                   results[0].trial_id, results[1].trial_id)));
        }
        CHECK(db::list_trials(b).size() == before);
        // --again: stored again, each a copy.
        o.again = true;
        const auto again = pipeline::import_file(o);
        CHECK(again.size() == made.size());
        CHECK(db::list_trials(b).size() == before + made.size());
    }
}

TEST_CASE("an export of a trial being recorded is refused, and a document that lies is named") {
    test::TempDir dir;
    db::Database a(dir.file("a.db"), db::OpenMode::create);
    db::TrialWriter w(a, {});
    w.add_sample({0, 0.0, 1.8e9, 1.0, "g", true, "x"});
    w.commit();
    try {
        pipeline::export_trials(a, db::list_trials(a), pipeline::ExportFormat::json, false);
        FAIL("a trial being recorded was exported");
    } catch (const pipeline::BadInput& e) {
        CHECK_THAT(e.what(), Catch::Contains("still being recorded"));
    }
    w.finish({db::TrialStatus::aborted, "Ctrl-C", 1, 0});
    auto j = nlohmann::json::parse(
        pipeline::export_trials(a, db::list_trials(a), pipeline::ExportFormat::json, false));
    CHECK(j["format"] == "siloflux trial 2");
    const std::string b = dir.file("b.db");
    for (const auto& [change, says] : std::vector<std::pair<std::string, std::string>>{
             {"status", "the stop document: the status 'finished' is not one of"},
             {"stop", "was still being recorded when it was exported"},
             {"source", "the start document: the source 'balance' is not one of"},
             {"fill", "the start document: its fill_kg is not a number"}}) {
        INFO(change);
        auto bad = j;
        if (change == "status") bad["documents"]["stop"]["status"] = "finished";
        if (change == "stop") bad["documents"]["stop"] = nullptr;
        if (change == "source") bad["documents"]["start"]["source"] = "balance";
        if (change == "fill") bad["documents"]["start"]["fill_kg"] = "3 kg";
        const std::string file = dir.file(change + ".json");
        std::ofstream(file) << bad.dump();
        pipeline::ImportOptions o;
        o.file = file;
        o.db_path = b;
        try {
            pipeline::import_file(o);
            FAIL("taken");
        } catch (const pipeline::BadInput& e) {
            CHECK_THAT(e.what(), Catch::Contains(says));
        }
        db::Database d(b, db::OpenMode::create);
        CHECK(db::list_trials(d).empty());  // nothing half written
    }
}

TEST_CASE("a replay keeps the original's documents: its notes, metadata and readings") {
    test::TempDir dir;
    db::Database a(dir.file("a.db"), db::OpenMode::create);
    const auto made = make_trials(a);
    pipeline::ReplayOptions o;
    o.db_path = dir.file("a.db");
    o.trial = std::to_string(made[0].id);
    o.max = true;
    std::atomic<bool> stop{false};
    const auto r = pipeline::replay_in_process(o, stop);
    REQUIRE(r.complete);
    // A replay is a new recording of the same lines: its own times of recording, command,
    // source, stop and events; everything else as the original's. Its settings are the
    // original's with the pace it was played at.
    auto aside = copy_fields;
    for (const char* c :
         {"created_utc", "source", "command", "siloflux_version", "seed", "wall_unix_s", "status",
          "reason", "stopped_utc", "sample_count", "bad_line_count", "settings_json"})
        aside.insert(c);
    {
        auto settings = nlohmann::json::parse(db::load_trial_start(a, r.trial_id).settings_json);
        CHECK(settings["replay_speed"] == "max");
        settings.erase("replay_speed");
        const auto original = db::load_trial_start(a, made[0].id).settings_json;
        CHECK(settings == nlohmann::json::parse(original.empty() ? "{}" : original));
    }
    for (const char* table : {"trials", "samples", "raw_lines"}) {
        INFO(table);
        CHECK(table_rows(a, table, table == std::string("trials") ? "id" : "trial_id", r.trial_id,
                         aside) == table_rows(a, table,
                                              table == std::string("trials") ? "id" : "trial_id",
                                              made[0].id, aside));
    }
    CHECK(db::find_trial(a, std::to_string(r.trial_id)).notes ==
          db::find_trial(a, std::to_string(made[0].id)).notes);
}

TEST_CASE("the copy rules: each kind of copy names its discharge, clock and parent") {
    db::Database d(":memory:", db::OpenMode::create);
    db::load_paper_catalog(d);
    db::TrialStart s;
    s.grain_id = db::find_grain(d, "glass-1.15").id;
    s.fill_kg = 2.5;
    db::TrialWriter w(d, s);
    w.finish({db::TrialStatus::complete, "", 0, 0});
    for (auto kind : {db::CopyKind::replay, db::CopyKind::reparse, db::CopyKind::import}) {
        INFO(db::to_string(kind));
        // Of a trial here: its parent, its catalog entries and fill where none were given.
        db::TrialStart c;
        auto id = pipeline::mark_copy(d, c, kind, {w.uid(), "", std::nullopt}, 2.0);
        REQUIRE(id);
        CHECK(*id == w.id());
        CHECK(c.copy_kind == kind);
        CHECK(c.copy_of_uid == w.uid());
        CHECK(c.time_scale == 2.0);
        CHECK(c.parent_trial_id == w.id());
        CHECK(c.grain_id == s.grain_id);
        CHECK(c.fill_kg == 2.5);
        // Given entries are kept.
        db::TrialStart given;
        given.fill_kg = 1.0;
        pipeline::mark_copy(d, given, kind, {w.uid(), "", std::nullopt});
        CHECK(given.fill_kg == 1.0);
        // What the caller was told stands (an export's fields), here too.
        db::TrialStart told;
        pipeline::mark_copy(d, told, kind, {w.uid(), "discharge", 3.0});
        CHECK(told.copy_of_uid == "discharge");
        CHECK(told.time_scale == 3.0);
        CHECK(told.parent_trial_id == w.id());
        // Of a trial elsewhere that was itself a copy: its discharge and its clock.
        db::TrialStart far;
        CHECK_FALSE(pipeline::mark_copy(d, far, kind, {"elsewhere", "discharge", 4.0}, 0.5));
        CHECK(far.copy_of_uid == "discharge");
        CHECK(far.time_scale == 2.0);
        CHECK_FALSE(far.parent_trial_id);
        // Of a copy here: the discharge it copies.
        db::TrialStart c2 = c;
        db::TrialWriter w2(d, c2);
        w2.finish({db::TrialStatus::complete, "", 0, 0});
        db::TrialStart c3;
        pipeline::mark_copy(d, c3, kind, {w2.uid(), "", std::nullopt});
        CHECK(c3.copy_of_uid == w.uid());
        CHECK(c3.time_scale == 2.0);
        CHECK(c3.parent_trial_id == w2.id());
    }
}
