// simulate --campaign through the CLI: a small sweep, its resume after SIGKILL, and bad files.
#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <fmt/format.h>
#include <signal.h>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <thread>
#include <tuple>

#include "db/database.hpp"
#include "process.hpp"

using namespace siloflux;
using siloflux::test::bin;
using siloflux::test::run;
namespace fs = std::filesystem;

namespace {

// Four small cases (250 grains, 1 s of discharge: about 2 s each on one core).
const char* tiny_campaign = R"({
  "name": "tiny",
  "base": {"silo-d": 20, "grains": 250, "discharge-s": 1.0, "balance": {"drop-height-mm": 50}},
  "grains": [{"name": "sim-2.00", "d": 2.0}],
  "apertures": [8, 10],
  "repeats": 2,
  "seed": 5
})";

int complete_cases(const std::string& db_path) {
    if (!fs::exists(db_path)) return 0;
    db::Database d(db_path, db::OpenMode::existing);
    return d.sql()
        .execAndGet(
            "SELECT count(*) FROM trials t JOIN trial_stops s ON s.trial_id = t.id WHERE s.status "
            "= 'complete' "
            "AND EXISTS (SELECT 1 FROM analyses a WHERE a.trial_id = t.id AND a.method = 'dem')")
        .getInt();
}

}  // namespace

TEST_CASE("simulate --campaign: killed mid-way, the same command records only the cases not done") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/c.db", file = dir + "/c.json";
    std::ofstream(file) << tiny_campaign;
    std::map<std::string, std::int64_t> before;  // case -> trial, as they stood at the kill
    {
        test::Background c({bin(), "simulate", "--campaign", file, "--db", db_path, "--jobs", "1"});
        // Generous: the loop ends at the first complete case, and a loaded CI machine is slow.
        auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(600);
        while (complete_cases(db_path) < 1 && std::chrono::steady_clock::now() < deadline)
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        ::kill(c.pid(), SIGKILL);
        c.terminate();
    }
    {
        db::Database d(db_path, db::OpenMode::existing);
        CHECK(d.sql().execAndGet("PRAGMA integrity_check").getString() == "ok");
        SQLite::Statement q(
            d.sql(),
            "SELECT json_extract(t.scenario_json, '$.case'), t.id FROM trials t "
            "JOIN trial_stops s ON s.trial_id = t.id WHERE s.status = 'complete' "
            "AND EXISTS (SELECT 1 FROM analyses a WHERE a.trial_id = t.id AND a.method = 'dem')");
        while (q.executeStep()) before[q.getColumn(0).getString()] = q.getColumn(1).getInt64();
    }
    INFO("cases complete at the kill: " << before.size());
    REQUIRE(before.size() >= 1);
    REQUIRE(before.size() < 4);  // killed before the end, or there is nothing to resume

    auto r = run({bin(), "simulate", "--campaign", file, "--db", db_path, "--jobs", "2", "--json"},
                 std::chrono::seconds(300));
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    auto j = nlohmann::json::parse(r.out);
    CHECK(j["done_before"].get<std::size_t>() == before.size());
    CHECK(j["recorded"].get<std::size_t>() == 4 - before.size());
    CHECK(j["failed"] == 0);

    db::Database d(db_path, db::OpenMode::existing);
    // Each case has exactly one complete, counted trial; those done before kept their trial.
    SQLite::Statement q(
        d.sql(),
        "SELECT json_extract(t.scenario_json, '$.case'), t.id, t.seed FROM trials t "
        "JOIN trial_stops s ON s.trial_id = t.id WHERE s.status = 'complete' "
        "AND NOT EXISTS (SELECT 1 FROM exclusions e WHERE e.trial_id = t.id)");
    std::map<std::string, std::int64_t> after;
    std::set<std::int64_t> seeds;
    while (q.executeStep()) {
        CHECK(after.count(q.getColumn(0).getString()) == 0);
        after[q.getColumn(0).getString()] = q.getColumn(1).getInt64();
        seeds.insert(q.getColumn(2).getInt64());
    }
    CHECK(after.size() == 4);
    CHECK(seeds ==
          std::set<std::int64_t>{5, 6, 7, 8});  // seed + case index, however the run was cut
    for (const auto& [k, id] : before) CHECK(after[k] == id);
    // Each case's trial has its three slices through the axis, stored once, whichever run
    // recorded it (cases run in parallel: the pictures are drawn one at a time).
    for (const auto& [k, id] : after) {
        SQLite::Statement p(d.sql(),
                            "SELECT group_concat(name, ','), min(substr(data, 1, 4) = x'89504e47') "
                            "FROM (SELECT name, data FROM trial_pictures WHERE trial_id = ? ORDER "
                            "BY rowid)");
        p.bind(1, id);
        REQUIRE(p.executeStep());
        INFO(k << ": trial " << id);
        CHECK(p.getColumn(0).getString() == "slice_opening,slice_mid,slice_end");
        CHECK(p.getColumn(1).getInt() == 1);  // each starts as a PNG does
    }
    // The killed trial (if the kill caught one recording) reads as interrupted, not as data.
    CHECK(
        d.sql()
            .execAndGet(
                "SELECT count(*) FROM trial_stops WHERE status NOT IN ('complete', 'interrupted')")
            .getInt() == 0);
    // A third run has nothing to do.
    auto again = run({bin(), "simulate", "--campaign", file, "--db", db_path, "--json"});
    REQUIRE(again.exit_code == 0);
    CHECK(nlohmann::json::parse(again.out)["done_before"] == 4);

    // The command it prints to analyse the campaign is one that works, as printed.
    auto told = run({bin(), "simulate", "--campaign", file, "--db", db_path});
    REQUIRE(told.exit_code == 0);
    const std::string lead = "analyse it with: siloflux ";
    const auto at = told.out.find(lead);
    INFO(told.out);
    REQUIRE(at != std::string::npos);
    std::vector<std::string> hint{bin()};
    std::istringstream words(
        told.out.substr(at + lead.size(), told.out.find('\n', at) - at - lead.size()));
    for (std::string w; words >> w;) hint.push_back(w);
    auto hinted = run(hint);
    INFO(hinted.out << hinted.err);
    CHECK(hinted.exit_code == 0);

    // The campaign analysis sees the two apertures and accounts for all four trials: each one
    // in its group, or left out with its reason (at D/d = 4 an arch can stop the flow at once).
    // One second of flow: the time window is set to fit it (the default 30 s would not). Runs
    // this small drain unsteadily (curved windows, left out by default): --accept-curved, since
    // what is counted here is where each trial went.
    auto an = run({bin(), "analyze", "--db", db_path, "--campaign", "--phi-ff", "0.56",
                   "--time-window", "0.2,0.7", "--accept-curved", "--json"});
    INFO(an.err << an.out);
    REQUIRE(an.exit_code == 0);
    auto aj = nlohmann::json::parse(an.out);
    REQUIRE(aj["groups"].size() == 2);
    int counted = 0;
    for (const auto& g : aj["groups"]) {
        CHECK(g["n"].get<int>() >= 1);
        counted += g["n"].get<int>();
    }
    for (const auto& [why, n] : aj["left_out"].items()) {
        INFO("left out: " << why);
        if (why.rfind("status ", 0) != 0)
            counted += n.get<int>();  // not the killed, interrupted trial
    }
    CHECK(counted == 4);
    fs::remove_all(dir);
}

TEST_CASE(
    "simulate --campaign with packings: one fill a grain for every aperture, and a case cut off "
    "resumes from its checkpoint") {
    auto dir = test::temp_dir();
    const auto campaign = [&](const std::string& name) {
        return fmt::format(R"({{
  "name": "{}",
  "base": {{"silo-d": 18, "grains": 300, "fill": "pack", "fall-s": 0.5, "discharge-s": 1.0}},
  "grains": [{{"name": "sim-2.00", "d": 2.0}}], "apertures": [8, 10], "repeats": 1, "seed": 5,
  "packings": "{}/packs", "checkpoint-every-s": 0.2, "transport": "memory"
}})",
                           name, dir);
    };
    // Unbroken, into one database; then the same campaign into another, killed once a
    // checkpoint of its first case is written, and run again.
    std::ofstream(dir + "/a.json") << campaign("packed");
    std::ofstream(dir + "/b.json") << campaign("packed");
    auto a = run(
        {bin(), "simulate", "--campaign", dir + "/a.json", "--db", dir + "/a.db", "--jobs", "1"},
        std::chrono::seconds(600));
    INFO(a.out << a.err);
    REQUIRE(a.exit_code == 0);
    CHECK_THAT(a.out, Catch::Contains("made the packing " + dir + "/packs/sim-2.00-r1.pack"));
    std::vector<std::string> packs;
    for (const auto& e : fs::directory_iterator(dir + "/packs")) packs.push_back(e.path().string());
    CHECK(packs == std::vector<std::string>{dir + "/packs/sim-2.00-r1.pack"});  // one for both
    const auto ckdir = dir + "/b.db.checkpoints";
    {
        test::Background b({bin(), "simulate", "--campaign", dir + "/b.json", "--db", dir + "/b.db",
                            "--jobs", "1"});
        auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(600);
        auto have_checkpoint = [&] {
            std::error_code ec;
            if (!fs::is_directory(ckdir, ec)) return false;
            for (const auto& e : fs::directory_iterator(ckdir, ec))
                if (e.path().extension() == ".checkpoint") return true;
            return false;
        };
        while (!have_checkpoint() && std::chrono::steady_clock::now() < deadline)
            std::this_thread::sleep_for(std::chrono::milliseconds(10));
        ::kill(b.pid(), SIGKILL);
        b.terminate();
    }
    REQUIRE(fs::exists(ckdir + "/packed-sim-2.00-D8-r1.checkpoint"));
    auto again = run({bin(), "simulate", "--campaign", dir + "/b.json", "--db", dir + "/b.db",
                      "--jobs", "1", "--json"},
                     std::chrono::seconds(600));
    INFO(again.out << again.err);
    REQUIRE(again.exit_code == 0);
    const auto aj = nlohmann::json::parse(again.out);
    CHECK(aj["recorded"] == 2);
    // The case cut off went on from its checkpoint, not from its start.
    bool resumed = false;
    for (const auto& c : aj["cases"])
        if (c["case"] == "sim-2.00-D8-r1") {
            REQUIRE(c["result"]["resumed"].is_object());
            CHECK(c["result"]["resumed"]["at_s"].get<double>() > 0);
            resumed = true;
        }
    CHECK(resumed);
    CHECK_FALSE(fs::exists(ckdir + "/packed-sim-2.00-D8-r1.checkpoint"));  // done: removed
    // The DEM's own record of each case, resumed or not, is the unbroken run's: the same packing
    // (the cases share its seed, 5), the same M(t) and fields, to the last bit.
    auto records = [&](const std::string& db_path) {
        db::Database d(db_path, db::OpenMode::existing);
        SQLite::Statement q(d.sql(),
                            "SELECT json_extract(t.scenario_json, '$.case'), t.seed, "
                            "a.results_json FROM trials t JOIN analyses a ON a.trial_id = t.id "
                            "WHERE a.method = 'dem' ORDER BY t.id");
        std::map<std::string, std::pair<std::int64_t, nlohmann::json>> out;
        while (q.executeStep())
            out[q.getColumn(0).getString()] = {q.getColumn(1).getInt64(),
                                               nlohmann::json::parse(q.getColumn(2).getString())};
        return out;
    };
    const auto ra = records(dir + "/a.db"), rb = records(dir + "/b.db");
    REQUIRE(ra.size() == 2);
    REQUIRE(rb.size() == 2);
    for (const auto& [k, v] : ra) {
        INFO(k);
        CHECK(v.first == 5);
        REQUIRE(rb.count(k) == 1);
        CHECK(rb.at(k).first == 5);
        CHECK(rb.at(k).second["Q_kg_s"] == v.second["Q_kg_s"]);
        CHECK(rb.at(k).second["aperture"] == v.second["aperture"]);
    }
    fs::remove_all(dir);
}

TEST_CASE("simulate --campaign: a case without a flux (an arch at D/d = 2) is said in words") {
    auto dir = test::temp_dir();
    std::ofstream(dir + "/c.json")
        << R"({"name": "clog", "base": {"silo-d": 12, "grains": 100, "discharge-s": 0.3,
  "balance": {"drop-height-mm": 50}}, "grains": [{"name": "sim-2.00", "d": 2.0}],
  "apertures": [4], "repeats": 1, "seed": 5})";
    auto r = run(
        {bin(), "simulate", "--campaign", dir + "/c.json", "--db", dir + "/c.db", "--jobs", "1"},
        std::chrono::seconds(120));
    INFO(r.out << r.err);
    CHECK_THAT(r.out, Catch::Contains("sim-2.00-D4-r1"));
    CHECK_THAT(r.out, Catch::Contains("no flux: the mass never rose above the noise"));
    CHECK(r.out.find("nan") == std::string::npos);  // (it printed "nan kg/s ... +nan %")
    fs::remove_all(dir);
}

TEST_CASE("simulate --campaign: bad campaign files and flags are refused, named, nothing written") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/c.db";
    auto bad = [&](const std::string& text, const std::string& expect) {
        std::ofstream(dir + "/bad.json") << text;
        auto r = run({bin(), "simulate", "--campaign", dir + "/bad.json", "--db", db_path});
        INFO(text << "\n-> " << r.err);
        CHECK(r.exit_code == 2);
        CHECK(r.err.find(expect) != std::string::npos);
        CHECK_FALSE(fs::exists(db_path));
    };
    const std::string ok_rest = R"("grains": [{"name": "g", "d": 2}], "apertures": [8])";
    bad(R"({"name": "x", "colour": 1, )" + ok_rest + "}", "unknown key 'colour'");
    bad(R"({)" + ok_rest + "}", "needs a \"name\"");
    bad(R"({"name": "x", "grains": [{"name": "g"}], "apertures": [8]})",
        "needs a \"name\" and a \"d\"");
    bad(R"({"name": "x", "grains": [{"name": "g", "d": 2}], "apertures": [-8]})", "not -8");
    bad(R"({"name": "x", "repeats": 0, )" + ok_rest + "}", "'repeats'");
    bad(R"({"name": "x", "repeats": 4294967297, )" + ok_rest + "}",
        "'repeats' must be a whole number 1 to 1000");
    bad(R"({"name": "x", "seed": -3, )" + ok_rest + "}",
        "'seed' must be a whole number >= 0, not -3");
    bad(R"({"name": "x", "base": {"threads": 1e300}, )" + ok_rest + "}",
        "'threads' must be a whole number");
    bad(R"({"name": "x", "base": {"D": 10}, )" + ok_rest + "}", "base.D is set per case");
    bad(R"({"name": "x", "base": {"colour": 1}, )" + ok_rest + "}", "unknown key 'colour'");
    bad(R"({"name": "x", "base": {"grains": 3}, )" + ok_rest + "}", "at least 10 grains");
    bad(R"({"name": "x", "base": {"balance": {"noise-g": "loud"}}, )" + ok_rest + "}",
        "balance.noise-g");
    bad(R"({"name": "x", "transport": "carrier pigeon", )" + ok_rest + "}",
        R"('transport' must be "pty" or "memory", not "carrier pigeon")");
    bad("{ not json", "not valid JSON");
    auto r = run({bin(), "simulate", "--campaign", dir + "/none.json", "--db", db_path});
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("cannot read the campaign file") != std::string::npos);
    std::ofstream(dir + "/ok.json") << tiny_campaign;
    auto f = run({bin(), "simulate", "--campaign", dir + "/ok.json", "--db", db_path, "--D", "12"});
    CHECK(f.exit_code == 2);
    CHECK(f.err.find("--D does not go with --campaign") != std::string::npos);
    auto t = run({bin(), "simulate", "--campaign", dir + "/ok.json", "--db", db_path, "--transport",
                  "wire"});
    CHECK(t.exit_code == 2);
    CHECK(t.err.find("'wire'") != std::string::npos);
    CHECK_FALSE(fs::exists(db_path));
    fs::remove_all(dir);
}

TEST_CASE(
    "simulate --campaign --export-slurm: an array of one task a case, run here, synced "
    "into one database") {
    auto dir = siloflux::test::temp_dir();
    const auto campaign = dir + "/c.json";
    {
        // Two cases of one grain sharing one packing (made by whichever task comes first).
        std::ofstream f(campaign);
        f << R"({"name": "arr", "base": {"silo-d": 20, "grains": 250, "discharge-s": 0.6,
                 "fill": "pack", "fall-s": 0.5, "no-recycle": true},
                 "grains": [{"name": "sim-2.00", "d": 2.0}], "apertures": [8, 10],
                 "repeats": 1, "seed": 5, "packings": "arr.packings"})";
    }
    const auto out = dir + "/array";
    auto r = run({bin(), "simulate", "--campaign", campaign, "--export-slurm", out,
                  "--cpus-per-task", "2", "--time", "0:30:00", "--partition", "bench"});
    INFO(r.out << r.err);
    REQUIRE(r.exit_code == 0);
    CHECK_THAT(r.out, Catch::Contains("2 cases as a Slurm array"));
    std::ifstream cases(out + "/cases.txt");
    std::stringstream cs;
    cs << cases.rdbuf();
    CHECK(cs.str() == "sim-2.00-D8-r1\nsim-2.00-D10-r1\n");
    std::ifstream sb(out + "/siloflux-dem.sbatch");
    std::stringstream ss;
    ss << sb.rdbuf();
    for (const char* line :
         {"#SBATCH --array=0-1\n", "#SBATCH --cpus-per-task=2\n", "#SBATCH --time=0:30:00\n",
          "#SBATCH --partition=bench\n", "##SBATCH --account=ACCOUNT\n"}) {
        INFO(line);
        CHECK(ss.str().find(line) != std::string::npos);
    }
    // Exported again into the same folder: refused, unless --force.
    r = run({bin(), "simulate", "--campaign", campaign, "--export-slurm", out});
    CHECK(r.exit_code == 2);
    CHECK_THAT(r.err, Catch::Contains("exists and is not empty"));
    // Bad settings, named.
    for (const auto& [flag, value, says] :
         std::vector<std::tuple<std::string, std::string, std::string>>{
             {"--cpus-per-task", "0", "--cpus-per-task must be 1 to 4096"},
             {"--time", "25:99", "--time must be a Slurm time limit"},
             {"--partition", "a b", "--partition must be a Slurm partition's name"}}) {
        r = run({bin(), "simulate", "--campaign", campaign, "--export-slurm", dir + "/bad", flag,
                 value});
        INFO(flag << " " << value << ": " << r.err);
        CHECK(r.exit_code == 2);
        CHECK_THAT(r.err, Catch::Contains(says));
        CHECK_FALSE(fs::exists(dir + "/bad"));
    }
    r = run({bin(), "simulate", "--campaign", campaign, "--cpus-per-task", "2"});
    CHECK(r.exit_code == 2);
    CHECK_THAT(r.err, Catch::Contains("--cpus-per-task goes with --export-slurm"));
    r = run({bin(), "simulate", "--campaign", campaign, "--case", "sim-2.00-D9-r1", "--db",
             dir + "/x.db"});
    CHECK(r.exit_code == 2);
    CHECK_THAT(r.err, Catch::Contains("no case sim-2.00-D9-r1 (its 2 cases run from "
                                      "sim-2.00-D8-r1 to sim-2.00-D10-r1)"));

    // The two tasks at once, as Slurm would start them (the script is bash; #SBATCH lines are
    // comments): one makes the packing, the other waits for it.
    {
        siloflux::test::Background t0(
            {"/usr/bin/env", "SLURM_ARRAY_TASK_ID=0", "bash", out + "/siloflux-dem.sbatch"});
        siloflux::test::Background t1(
            {"/usr/bin/env", "SLURM_ARRAY_TASK_ID=1", "bash", out + "/siloflux-dem.sbatch"});
        CHECK(t0.wait(std::chrono::seconds(300)) == 0);
        CHECK(t1.wait(std::chrono::seconds(300)) == 0);
    }
    CHECK(complete_cases(out + "/tasks/sim-2.00-D8-r1.db") == 1);
    CHECK(complete_cases(out + "/tasks/sim-2.00-D10-r1.db") == 1);
    CHECK(fs::exists(out + "/arr.packings/sim-2.00-r1.pack"));
    // A task run again does nothing: its case is done.
    r = run({"/usr/bin/env", "SLURM_ARRAY_TASK_ID=1", "bash", out + "/siloflux-dem.sbatch"});
    CHECK(r.exit_code == 0);
    // The sync job: both trials in arr.db, the same uids; again, nothing added.
    r = run({"/bin/bash", out + "/siloflux-sync.sbatch"});
    INFO(r.out << r.err);
    REQUIRE(r.exit_code == 0);
    CHECK_THAT(r.out, Catch::Contains("1 trial inserted"));
    CHECK(complete_cases(out + "/arr.db") == 2);
    r = run({"/bin/bash", out + "/siloflux-sync.sbatch"});
    CHECK(r.exit_code == 0);
    CHECK_THAT(r.out, Catch::Contains("0 trials inserted, 1 already there"));
    CHECK(complete_cases(out + "/arr.db") == 2);
    {
        db::Database lab(out + "/arr.db", db::OpenMode::existing);
        db::Database task(out + "/tasks/sim-2.00-D8-r1.db", db::OpenMode::existing);
        const std::string uid = task.sql().execAndGet("SELECT uid FROM trials").getString();
        CHECK(lab.sql()
                  .execAndGet(fmt::format("SELECT count(*) FROM trials WHERE uid = '{}'", uid))
                  .getInt() == 1);
    }
    // The campaign, run on the merged database, finds every case done.
    r = run({bin(), "simulate", "--campaign", out + "/campaign.json", "--db", out + "/arr.db"});
    CHECK(r.exit_code == 0);
    CHECK_THAT(r.out, Catch::Contains("0 recorded now, 2 done before, 0 failed"));
}
