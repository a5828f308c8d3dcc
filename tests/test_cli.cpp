// The siloflux binary end to end: sim-scale on a pseudo-terminal, acquire through the real
// driver into SQLite, analyze; --help everywhere; bad input everywhere.
#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <fmt/format.h>
#include <signal.h>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>
#include <random>
#include <set>
#include <sstream>
#include <thread>

#include "daq/pty.hpp"
#include "db/database.hpp"
#include "fake_clock.hpp"
#include "process.hpp"
#include "skip.hpp"

using namespace siloflux;
using siloflux::test::bin;
using siloflux::test::run;
namespace fs = std::filesystem;

namespace {

// One trial recorded from a simulated balance process by an acquire process.
void acquire_from_sim_scale(const std::string& mode) {
    auto dir = test::temp_dir();
    auto db_path = dir + "/trials.db";
    const double Q_g_s = 300.0;
    test::Background scale({bin(), "sim-scale", "--flux-g-s", "300", "--open-at", "1", "--fill-g",
                            "6000", "--seed", "7"});
    auto port = scale.first_line();
    REQUIRE(port.rfind("/dev/pts/", 0) == 0);

    const double duration_s = 10.0;
    auto r = run({bin(), "acquire", "--port", port, "--db", db_path, "--mode", mode, "--duration",
                  "10", "--json", "--quiet", "--fill-kg", "6"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    auto j = nlohmann::json::parse(r.out);
    CHECK(j["status"] == "complete");
    CHECK(j["source"] == "simulation");
    CHECK(j["bad_lines"] == 0);
    // At least 95 % of the 10 Hz samples expected over the recording time.
    CHECK(j["samples"].get<double>() >= 0.95 * 10.0 * duration_s);
    std::int64_t id = j["trial_id"];

    {
        db::Database d(db_path, db::OpenMode::existing);
        SQLite::Statement q(d.sql(),
                            "SELECT t_s, wall_unix_s FROM samples WHERE trial_id = ? ORDER BY seq");
        q.bind(1, id);
        double last_t = -1, last_w = 0;
        int n = 0;
        while (q.executeStep()) {
            double t = q.getColumn(0).getDouble(), w = q.getColumn(1).getDouble();
            // Never backwards; equal when two lines complete in one read (a loaded host).
            CHECK(t >= last_t);
            CHECK(w >= last_w);
            last_t = t;
            last_w = w;
            ++n;
        }
        CHECK(n == j["samples"].get<int>());
        SQLite::Statement stop(d.sql(),
                               "SELECT status, sample_count FROM trial_stops WHERE trial_id = ?");
        stop.bind(1, id);
        REQUIRE(stop.executeStep());
        CHECK(stop.getColumn(0).getString() == "complete");
        CHECK(stop.getColumn(1).getInt() == n);
        SQLite::Statement src(d.sql(),
                              "SELECT source, settings_json, command FROM trials WHERE id = ?");
        src.bind(1, id);
        REQUIRE(src.executeStep());
        CHECK(src.getColumn(0).getString() == "simulation");
        auto settings = nlohmann::json::parse(src.getColumn(1).getString());
        CHECK(settings["mode"] == mode);
        CHECK(settings["balance_serial"] == "SIM-0000001");
        CHECK(src.getColumn(2).getString().find("acquire") != std::string::npos);
    }

    auto a = run({bin(), "analyze", "--db", db_path, "--trial", std::to_string(id), "--json"});
    INFO(a.err);
    REQUIRE(a.exit_code == 0);
    auto aj = nlohmann::json::parse(a.out);
    // Within 1 % of the model's Q (the issue's bound; the model's slope is exact after onset).
    CHECK(aj["Q_kg_s"].get<double>() == Approx(Q_g_s / 1000.0).epsilon(0.01));
    CHECK(aj["window"]["rule"] == "mass");
    CHECK(aj["classification"] == "steady");
    CHECK(scale.terminate() == 0);
    fs::remove_all(dir);
}

}  // namespace

TEST_CASE("acquire from sim-scale on a pty in continuous mode") {
    acquire_from_sim_scale("continuous");
}

TEST_CASE("acquire from sim-scale on a pty in poll mode") { acquire_from_sim_scale("poll"); }

TEST_CASE("SIGTERM during acquisition ends the trial aborted, with its stop record") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/t.db";
    test::Background scale({bin(), "sim-scale"});
    auto port = scale.first_line();
    {
        test::Background acq({bin(), "acquire", "--port", port, "--db", db_path, "--quiet"});
        std::this_thread::sleep_for(std::chrono::seconds(3));
        CHECK(acq.terminate() == 1);
    }
    auto r = run({bin(), "trials", "list", "--db", db_path, "--json"});
    REQUIRE(r.exit_code == 0);
    auto j = nlohmann::json::parse(r.out);
    REQUIRE(j.size() == 1);
    CHECK(j[0]["status"] == "aborted");
    CHECK(j[0]["samples"].get<int>() > 5);
    // The signal is named: not taken for the operator's Ctrl-C.
    // The reason as docs/reliability.md quotes it.
    CHECK_THAT(j[0]["reason"].get<std::string>(),
               Catch::Contains("ended by SIGTERM (a service manager, kill, a shutdown)"));
    // trials show gives the whole start document; repeat gives an acquire that runs the same.
    auto show = run({bin(), "trials", "show", "--db", db_path, "1"});
    REQUIRE(show.exit_code == 0);
    for (const char* field : {"silo", "operator", "notes", "settings"})
        CHECK_THAT(show.out, Catch::Contains(field));
    auto rep = run({bin(), "trials", "repeat", "--db", db_path, "1"});
    REQUIRE(rep.exit_code == 0);
    CHECK_THAT(rep.out, Catch::Contains("--port " + port));
    fs::remove_all(dir);
}

TEST_CASE("SIGKILL during acquisition: integrity kept, old samples kept, then interrupted") {
    // Killed at three random moments. Every sample older than the commit interval (1 s) must
    // be on disk; readers see 'recording' before the kill and 'interrupted' after; the next
    // writing command records the recovery.
    auto dir = test::temp_dir();
    auto db_path = dir + "/kill.db";
    test::Background scale({bin(), "sim-scale", "--flux-g-s", "100"});
    auto port = scale.first_line();
    std::mt19937 rng(std::random_device{}());
    std::uniform_real_distribution<double> when(0.5, 4.0);
    for (int round = 0; round < 3; ++round) {
        test::Background acq({bin(), "acquire", "--port", port, "--db", db_path, "--quiet"});
        // The bound below holds once the recorder is streaming: wait for its first commit
        // (set-up takes longer under sanitizers), then kill at a random moment after it.
        auto on_disk = [&] {
            db::Database d(db_path, db::OpenMode::existing);
            return d.sql()
                .execAndGet(
                    "SELECT count(*) FROM samples WHERE trial_id = "
                    "(SELECT max(id) FROM trials) AND "
                    "(SELECT count(*) FROM trials) = " +
                    std::to_string(round + 1))
                .getInt();
        };
        auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
        while ((!fs::exists(db_path) || on_disk() == 0) &&
               std::chrono::steady_clock::now() < deadline)
            std::this_thread::sleep_for(std::chrono::milliseconds(50));
        REQUIRE(on_disk() > 0);
        double wait_s = when(rng);
        std::this_thread::sleep_for(std::chrono::duration<double>(wait_s));
        auto listing =
            run({bin(), "trials", "list", "--db", db_path, "--json", "--status", "recording"});
        REQUIRE(listing.exit_code == 0);
        CHECK(nlohmann::json::parse(listing.out).size() == 1);
        double kill_wall = db::unix_now_s();
        ::kill(acq.pid(), SIGKILL);
        acq.terminate();  // reaps it
        {
            // Read only, as a reader would: a writing open would record the recovery itself.
            db::Database d(db_path, db::OpenMode::read_only);
            CHECK(d.sql().execAndGet("PRAGMA integrity_check").getString() == "ok");
            auto last = d.sql().execAndGet(
                "SELECT max(wall_unix_s) FROM samples WHERE trial_id = (SELECT max(id) FROM "
                "trials)");
            INFO("round " << round << " killed " << wait_s << " s after its first commit");
            // The last sample on disk is at most the commit interval (1 s) plus one sample
            // period (0.1 s) and scheduling slack (0.2 s) older than the kill.
            CHECK(last.getDouble() >= kill_wall - 1.3);
        }
        auto after = run({bin(), "trials", "list", "--db", db_path, "--json"});
        auto j = nlohmann::json::parse(after.out);
        CHECK(j.back()["status"] == "interrupted");
    }
    // A killed recorder leaves its disk-full reserve beside the database; the recovery removes
    // it. Rounds 1 and 2 were recovered by the next round's recorder: one reserve is left.
    auto reserves = [&] {
        int n = 0;
        for (const auto& e : fs::directory_iterator(dir))
            n += e.path().filename().string().find("kill.db.reserve-") == 0;
        return n;
    };
    CHECK(reserves() == 1);
    // The next command that writes (here: the catalog) records the recovery of the last.
    REQUIRE(run({bin(), "catalog", "silo", "--db", db_path, "s1", "--diameter", "100"}).exit_code ==
            0);
    CHECK(reserves() == 0);
    auto acq =
        run({bin(), "acquire", "--port", port, "--db", db_path, "--quiet", "--duration", "1"});
    CHECK(acq.exit_code == 0);
    db::Database d(db_path, db::OpenMode::existing);
    CHECK(d.sql().execAndGet("SELECT count(*) FROM events WHERE kind = 'recovered'").getInt() == 3);
    CHECK(d.sql()
              .execAndGet("SELECT count(*) FROM trial_stops WHERE status = 'interrupted'")
              .getInt() == 3);
    fs::remove_all(dir);
}

TEST_CASE("CSV export round trip: every value, unit, flag and time comes back") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/x.db";
    test::Background scale({bin(), "sim-scale", "--flux-g-s", "50", "--open-at", "0.5"});
    auto port = scale.first_line();
    REQUIRE(run({bin(), "acquire", "--port", port, "--db", db_path, "--quiet", "--duration", "3"})
                .exit_code == 0);
    auto out = dir + "/t.csv";
    auto r =
        run({bin(), "trials", "export", "--db", db_path, "1", "--format", "csv", "--out", out});
    REQUIRE(r.exit_code == 0);
    std::ifstream f(out);
    std::string header;
    std::getline(f, header);
    CHECK(header ==
          "trial_id,trial_uid,seq,t_s,wall_time_utc,value,unit,mass_g,stable,raw,event,note,"
          "wall_unix_s,document");
    db::Database d(db_path, db::OpenMode::existing);
    SQLite::Statement q(d.sql(),
                        "SELECT seq, t_s, value, unit, stable, raw, wall_unix_s FROM samples "
                        "WHERE trial_id = 1 ORDER BY seq");
    std::string line;
    int rows = 0;
    int event_rows = 0;
    // First the trial's documents, in one row: its last field, quoted JSON.
    REQUIRE(std::getline(f, line));
    CHECK_THAT(line, Catch::StartsWith("1,") && Catch::Contains(",\"{\"\"documents\"\""));
    while (std::getline(f, line)) {
        std::vector<std::string> cols;
        std::stringstream ss(line + ",");  // (the trailing empty note is a field too)
        std::string c;
        while (std::getline(ss, c, ',')) cols.push_back(c);
        REQUIRE(cols.size() == 14);
        if (!cols[10].empty()) {  // an event row: its kind, no sample
            CHECK(cols[2].empty());
            ++event_rows;
            continue;
        }
        REQUIRE(q.executeStep());
        CHECK(std::stoll(cols[2]) == q.getColumn(0).getInt64());
        CHECK(std::stod(cols[3]) == q.getColumn(1).getDouble());  // to the last digit
        CHECK(std::stod(cols[5]) == q.getColumn(2).getDouble());
        CHECK(cols[6] == q.getColumn(3).getString());
        CHECK(std::stoi(cols[8]) == q.getColumn(4).getInt());
        CHECK(cols[9] == q.getColumn(5).getString());
        CHECK(std::stod(cols[12]) == q.getColumn(6).getDouble());  // the wall time, every digit
        ++rows;
    }
    CHECK_FALSE(q.executeStep());
    CHECK(rows > 25);
    CHECK(event_rows >= 2);  // recording_started and recording_ended at least
    auto j = run({bin(), "trials", "export", "--db", db_path, "--all", "--format", "json"});
    REQUIRE(j.exit_code == 0);
    CHECK(nlohmann::json::parse(j.out)[0]["samples"].size() == static_cast<std::size_t>(rows));
    // Bad export arguments.
    CHECK(run({bin(), "trials", "export", "--db", db_path, "1", "--format", "xls"}).exit_code == 2);
    CHECK(run({bin(), "trials", "export", "--db", db_path}).exit_code == 2);
    CHECK(run({bin(), "trials", "export", "--db", db_path, "1", "--out", dir + "/nope/t.csv"})
              .exit_code == 2);
    CHECK_FALSE(fs::exists(dir + "/nope"));
    // Delete asks: without a terminal and without --yes it refuses.
    auto del = run({bin(), "trials", "delete", "--db", db_path, "1"});
    CHECK(del.exit_code == 2);
    CHECK(run({bin(), "trials", "delete", "--db", db_path, "1", "--yes"}).exit_code == 0);
    CHECK(run({bin(), "trials", "show", "--db", db_path, "1"}).exit_code == 2);
    fs::remove_all(dir);
}

TEST_CASE("every command answers --help with exit code 0") {
    const std::vector<std::vector<std::string>> cmds = {{},
                                                        {"ports"},
                                                        {"sim-scale"},
                                                        {"acquire"},
                                                        {"trials"},
                                                        {"trials", "list"},
                                                        {"trials", "show"},
                                                        {"catalog"},
                                                        {"catalog", "load-paper"},
                                                        {"catalog", "list"},
                                                        {"catalog", "show"},
                                                        {"catalog", "grain"},
                                                        {"catalog", "aperture"},
                                                        {"catalog", "silo"},
                                                        {"analyze"},
                                                        {"trials", "export"},
                                                        {"sync"},
                                                        {"trials", "delete"},
                                                        {"trials", "exclude"},
                                                        {"trials", "include"},
                                                        {"trials", "coverage"},
                                                        {"trials", "plan"},
                                                        {"trials", "repeat"},
                                                        {"dem"},
                                                        {"dem", "run"},
                                                        {"report"},
                                                        {"simulate"},
                                                        {"import"},
                                                        {"reparse"},
                                                        {"replay"},
                                                        {"demo"}};
    for (auto c : cmds) {
        std::vector<std::string> argv{bin()};
        argv.insert(argv.end(), c.begin(), c.end());
        argv.emplace_back("--help");
        auto r = run(argv);
        INFO(argv.size());
        CHECK(r.exit_code == 0);
        CHECK(r.out.find("Usage") != std::string::npos);
    }
}

TEST_CASE("bad arguments: one clear message naming the value, exit code 2, nothing written") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/never.db";
    daq::PseudoTerminal pty;  // a real device path for the argument checks
    struct Case {
        std::vector<std::string> args;
        std::string needle;
    };
    const std::vector<Case> cases = {
        {{"acquire", "--port", "/dev/nonexistent-siloflux", "--db", db_path},
         "/dev/nonexistent-siloflux"},
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--baud", "1234"}, "1234"},
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--mode", "stream"}, "stream"},
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--parity", "mark"}, "mark"},
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--grain", "sand"}, "never.db"},
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--fill-kg", "-1"}, "-1"},
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--fill-kg", "lots"}, "lots"},
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--period-ms", "5"}, "5"},
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--give-up-after", "0"},
         "--give-up-after must be 1 to 86400 s, not 0"},
        {{"acquire", "--db", db_path}, "--port"},
        {{"analyze", "--db", db_path, "--trial", "1"}, "never.db"},
        {{"trials", "list", "--db", db_path}, "never.db"},
        {{"sim-scale", "--rate-hz", "0"}, "rate"},
        {{"sim-scale", "--style", "fancy"}, "fancy"},
        {{"frobnicate"}, "frobnicate"},
        // A duration of 0 s is not "until killed" (that is no --duration at all).
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--duration", "0"}, "--duration"},
        {{"replay", "--db", db_path, "--trial", "1", "--speed", "2", "--max"}, "not both"},
        {{"replay", "--db", db_path, "--trial", "1", "--symlink", dir + "/bal"}, "--to-pty"},
        {{"ports", "--probe", "--baud", "7"}, "baud rate 7"},
        // The DEM's values are given and refused in mm, not in metres.
        {{"dem", "run", "--d", "-2"}, "d must be > 0 mm, not -2 mm"},
        // A range is stated as the check has it: 0 is outside "more than 0".
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--setup-timeout", "0"},
         "--setup-timeout must be more than 0 and at most 60 s, not 0"},
        {{"dem", "run", "--discharge-s", "0"},
         "--discharge-s must be more than 0 and at most 3600 s, not 0"},
        // Values no bench can have.
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--temperature-c", "-500"},
         "--temperature-c must be -40 to 60 °C, not -500"},
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--tare-g", "-5"},
         "--tare-g must be 0 to 100000 g, not -5"},
        {{"dem", "run", "--seed", "-1"}, "not '-1'"},
        // Paths that cannot be used, found before anything runs.
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--capture", "/no/dir/x"},
         "there is no folder /no/dir"},
        {{"dem", "run", "--grains", "100", "--out", "/proc/siloflux-x"},
         "--out /proc/siloflux-x: cannot create a folder there"},
        {{"acquire", "--port", dir + "/notes.csv", "--db", db_path},
         "notes.csv is a file, not a serial device"},
        {{"acquire", "--port", "/dev/null", "--db", db_path}, "/dev/null is a device that is not"},
        {{"acquire", "--port", dir, "--db", db_path}, "is a folder, not a serial device"},
        {{"import", dir, "--db", db_path}, "is a folder; import reads one file"},
        // The noise burst's own form, not the two numbers of the pair inside it.
        {{"sim-scale", "--noise", "3,10"}, "--noise takes AT,LEN,SPLIT"},
        // What only a campaign uses is refused with one trial, not ignored.
        {{"analyze", "--db", db_path, "--trial", "1", "--campaign"}, "not both"},
        {{"analyze", "--db", db_path, "--trial", "1", "--phi-ff", "0.5"},
         "--phi-ff is for a campaign's phi_ff"},
        {{"analyze", "--db", db_path, "--trial", "1", "--threshold", "20"}, "--threshold is for"},
        {{"analyze", "--db", db_path, "--trial", "1", "--grain", "sand"},
         "choose a campaign's trials"},
        // A key given twice in a scenario: nlohmann-json would keep the second without a word.
        {{"simulate", "--scenario", dir + "/twice.json", "--db", db_path},
         "the key \"D\" is given twice in one object"},
        {{"simulate", "--scenario", dir + "/nested.json", "--db", db_path},
         "the key \"balance\".\"noise_g\" is given twice"},
    };
    std::ofstream(dir + "/notes.csv") << "t,m\n0,1\n";
    std::ofstream(dir + "/twice.json") << R"({"D": 8, "grains": 300, "D": 9})";
    std::ofstream(dir + "/nested.json")
        << R"({"D": 8, "balance": {"noise_g": 0.1, "noise_g": 0.2}, "runs": [{"D": 1}, {"D": 2}]})";
    for (const auto& c : cases) {
        std::vector<std::string> argv{bin()};
        argv.insert(argv.end(), c.args.begin(), c.args.end());
        auto r = run(argv);
        INFO(c.args[0] << " ... " << c.needle << "\nstderr: " << r.err);
        CHECK(r.exit_code == 2);
        CHECK(r.err.find(c.needle) != std::string::npos);
        CHECK_FALSE(fs::exists(db_path));
    }
    fs::remove_all(dir);
}

TEST_CASE("bad input against an existing database: named, exit code 2, nothing written") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/lab.db";
    REQUIRE(run({bin(), "catalog", "load-paper", "--db", db_path}).exit_code == 0);
    REQUIRE(
        run({bin(), "catalog", "silo", "--db", db_path, "narrow", "--diameter", "50"}).exit_code ==
        0);
    REQUIRE(run({bin(), "catalog", "aperture", "--db", db_path, "pinhole", "--D", "2"}).exit_code ==
            0);
    auto size_before = fs::file_size(db_path);
    daq::PseudoTerminal pty;
    struct Case {
        std::vector<std::string> args;
        std::string needle;
    };
    const std::vector<Case> cases = {
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--grain", "sand"},
         "unknown grain 'sand'"},
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--aperture", "11"}, "ambiguous"},
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--silo", "tank"}, "tank"},
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--aperture", "D70.0", "--silo",
          "narrow"},
         "not smaller"},
        {{"catalog", "aperture", "--db", db_path, "neg", "--D", "-2"}, "-2"},
        {{"catalog", "grain", "--db", db_path, "glass-0.26", "--d", "0.26"}, "exists already"},
        {{"catalog", "grain", "--db", db_path, "g", "--d", "1", "--phi-cyl", "1.3"}, "phi_cyl"},
        {{"catalog", "grain", "--db", db_path, "g", "--d", "1e300"},
         "grain d must be more than 0 and at most 100 mm, not 1e+300"},
        {{"catalog", "grain", "--db", db_path, "   ", "--d", "2"}, "the name is only blanks"},
        {{"catalog", "grain", "--db", db_path, " g", "--d", "2"}, "starts or ends with a blank"},
        {{"catalog", "grain", "--db", db_path, "g", "--d", "2", "--d-std", "5"},
         "grain d std must be at least 0 and less than 0.6 mm (0.3 d), not 5"},
        // D/d <= 1: no grain can pass.
        {{"acquire", "--port", pty.slave_path(), "--db", db_path, "--grain", "glass-2.10",
          "--aperture", "pinhole"},
         "aperture pinhole (D = 2 mm) is no wider than grain glass-2.10"},
        {{"analyze", "--db", db_path, "--trial", "42"}, "no trial '42'"},
        {{"analyze", "--db", db_path, "--trial", "1", "--window-kg", "abc"}, "abc"},
        {{"trials", "show", "--db", db_path, "nope"}, "nope"},
        {{"trials", "list", "--db", db_path, "--status", "sleeping"}, "sleeping"},
        {{"trials", "list", "--db", db_path, "--source", "moon"}, "moon"},
        {{"catalog", "list", "--db", db_path, "planets"}, "planets"},
        {{"catalog", "show", "--db", db_path, "unobtainium"}, "unobtainium"},
        // A date that is not a date, and a grain the catalog does not have, are named: not
        // taken for "no trial matches".
        {{"trials", "list", "--db", db_path, "--since", "yesterday"},
         "--since 'yesterday' is not a date"},
        {{"trials", "list", "--db", db_path, "--since", "2026-13-45"}, "no such month"},
        {{"trials", "list", "--db", db_path, "--D-min", "-3"}, "--D-min must be > 0, not -3"},
        {{"trials", "list", "--db", db_path, "--until", "2026-02-30"}, "no such day"},
        {{"trials", "list", "--db", db_path, "--grain", "nope"}, "unknown grain 'nope'"},
        {{"analyze", "--db", db_path, "--campaign", "--grain", "nope"}, "unknown grain 'nope'"},
        // Names are unique across grains, apertures and silos.
        {{"catalog", "aperture", "--db", db_path, "glass-2.10", "--D", "5"}, "unique across"},
        // An option that names one of a few choices says which.
        {{"dem", "run", "--fill", "sand"}, "--fill must be rain or pack, not 'sand'"},
        {{"simulate", "--db", db_path, "--transport", "carrier"},
         "--transport must be pty or memory, not 'carrier'"},
    };
    for (const auto& c : cases) {
        std::vector<std::string> argv{bin()};
        argv.insert(argv.end(), c.args.begin(), c.args.end());
        auto r = run(argv);
        INFO(c.args[0] << " ... " << c.needle << "\nstderr: " << r.err);
        CHECK(r.exit_code == 2);
        CHECK(r.err.find(c.needle) != std::string::npos);
    }
    db::Database d(db_path, db::OpenMode::existing);
    CHECK(d.sql().execAndGet("SELECT count(*) FROM trials").getInt() == 0);
    CHECK(fs::file_size(db_path) == size_before);
    // A text file given as the database.
    std::ofstream(dir + "/notes.txt")
        << "grain batch 7 looked damp today, and so on and so forth\n";
    auto r = run({bin(), "trials", "list", "--db", dir + "/notes.txt"});
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("notes.txt") != std::string::npos);
    fs::remove_all(dir);
}

TEST_CASE("a port where no balance answers: exit 1, the clear message, no database created") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/never.db";
    daq::PseudoTerminal silent;
    auto r = run({bin(), "acquire", "--port", silent.slave_path(), "--db", db_path,
                  "--setup-timeout", "0.5", "--quiet"});
    CHECK(r.exit_code == 1);
    CHECK(r.err.find("no OHAUS balance answered on " + silent.slave_path() +
                     " at 9600 8N1 within 0.5 s") != std::string::npos);
    CHECK_FALSE(fs::exists(db_path));
    fs::remove_all(dir);
}

TEST_CASE("dem run: a small silo through the CLI, its files and JSON, bad values refused") {
    auto dir = test::temp_dir();
    auto r = run({bin(),     "dem",           "run", "--grains",      "400",        "--D",
                  "10",      "--silo-d",      "24",  "--discharge-s", "0.4",        "--threads",
                  "2",       "--seed",        "5",   "--out",         dir + "/run", "--json",
                  "--quiet", "--snapshot-hz", "200"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    auto j = nlohmann::json::parse(r.out);
    CHECK(j["grains"] == 400);
    CHECK(j["Q_kg_s"].get<double>() > 0);
    CHECK(j["Q_interval_kg_s"].size() == 2);
    CHECK(j["throughput_particle_steps_per_s"].get<double>() > 0);
    CHECK(j["aperture"]["snapshots"].get<int>() > 10);
    std::ifstream csv(dir + "/run/mass_out.csv");
    std::string header;
    std::getline(csv, header);
    CHECK(header == "t_s,mass_out_kg");
    CHECK(fs::exists(dir + "/run/run.json"));
    // The slices through the axis: the opening, mid-discharge, the end; each a PNG. At the
    // opening every grain in the slice is inside the silo (the walls at 12 mm) and above the
    // plate (a contact's overlap: under 2 % of d); fewer remain at the end than at the opening
    // (grains are recycled onto the top, so the slice holds about as many: a fifth either way).
    REQUIRE(j["slices"].size() == 3);
    CHECK(j["slices"][0]["name"] == "opening");
    CHECK(j["slices"][1]["t_s"].get<double>() == Approx(0.2).margin(0.006));
    CHECK(j["slices"][2]["name"] == "end");
    const int at_open = j["slices"][0]["grains"];
    CHECK(at_open > 20);
    CHECK(j["slices"][0]["max_abs_x_plus_r_m"].get<double>() < 0.012 + 0.02 * 0.002);
    CHECK(j["slices"][0]["min_z_minus_r_m"].get<double>() > -0.02 * 0.002);
    CHECK(j["slices"][2]["grains"].get<int>() == Approx(at_open).epsilon(0.2));
    for (const char* name : {"opening", "mid", "end"}) {
        auto png = dir + "/run/slice_" + std::string(name) + ".png";
        INFO(png);
        REQUIRE(fs::exists(png));
        std::ifstream f(png, std::ios::binary);
        std::string magic(8, '\0');
        f.read(magic.data(), 8);
        CHECK(magic == "\x89PNG\r\n\x1a\n");
        CHECK(fs::file_size(png) > 20000);  // discs, walls, a colour bar: not an empty page
    }
    // A run without a flow (10 grains leave less than the threshold of 0.5 g) says so, exits 1,
    // and leaves the earlier run's files in --out as they were.
    {
        std::ifstream before(dir + "/run/mass_out.csv");
        std::string kept((std::istreambuf_iterator<char>(before)), {});
        auto none = run({bin(), "dem", "run", "--grains", "10", "--discharge-s", "0.2", "--out",
                         dir + "/run", "--quiet"});
        INFO(none.out << none.err);
        CHECK(none.exit_code == 1);
        CHECK_THAT(none.out, Catch::Contains("no flow"));
        CHECK(none.out.find("Q = ") == std::string::npos);
        std::ifstream after(dir + "/run/mass_out.csv");
        CHECK(std::string((std::istreambuf_iterator<char>(after)), {}) == kept);
        CHECK(fs::exists(dir + "/run.failed/mass_out.csv"));
    }
    // Ctrl-C during the discharge: what was computed is written, marked partial, beside --out
    // (it used to be lost). The dump's collection appears at the opening: the discharge has begun.
    {
        const auto frames = dir + "/frames", out = dir + "/cut";
        test::Background dem({bin(),  "dem",           "run", "--grains", "300",  "--d",
                              "2",    "--D",           "8",   "--silo-d", "20",   "--fill",
                              "pack", "--discharge-s", "600", "--dump",   frames, "--dump-hz",
                              "1",    "--out",         out,   "--quiet"});
        const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(120);
        while (!fs::exists(frames + "/grains.pvd") && std::chrono::steady_clock::now() < until)
            std::this_thread::sleep_for(std::chrono::milliseconds(50));
        REQUIRE(fs::exists(frames + "/grains.pvd"));
        std::this_thread::sleep_for(std::chrono::milliseconds(1500));
        ::kill(dem.pid(), SIGINT);
        CHECK(dem.wait(std::chrono::seconds(60)) == 1);
        CHECK_FALSE(fs::exists(out));  // no earlier run there; the partial one goes beside it
        std::ifstream js(out + ".interrupted/run.json");
        REQUIRE(js);
        auto pj = nlohmann::json::parse(js);
        REQUIRE(pj["partial"].is_object());
        const double stopped = pj["partial"]["stopped_at_s"].get<double>();
        CHECK(stopped > 0);
        CHECK(stopped < 600);
        CHECK(pj["partial"]["of_discharge_s"] == 600);
        std::ifstream pcsv(out + ".interrupted/mass_out.csv");
        std::string line, last;
        int rows = 0;
        std::getline(pcsv, line);
        CHECK(line == "t_s,mass_out_kg");
        while (std::getline(pcsv, line)) last = line, ++rows;
        CHECK(rows >= 2);
        // Every sample computed, the last one the time the run stopped (200 Hz from t = 0).
        CHECK(std::stod(last.substr(0, last.find(','))) == Approx(stopped).margin(1e-6));
        CHECK(rows == static_cast<int>(std::lround(stopped * 200)) + 1);
    }
    for (const auto& bad :
         std::vector<std::vector<std::string>>{{"--D", "50", "--silo-d", "40"},
                                               {"--dt", "1e-3"},
                                               {"--grains", "5"},
                                               {"--grains", "100", "--fill-kg", "1"},
                                               {"--e", "1.5"},
                                               {"--threads", "0"},
                                               {"--discharge-s", "-1"},
                                               {"--fill", "funnel"},
                                               {"--fill", "pack", "--fall-s", "0"}}) {
        std::vector<std::string> argv{bin(), "dem", "run", "--quiet"};
        argv.insert(argv.end(), bad.begin(), bad.end());
        auto b = run(argv);
        INFO(bad[0] << ": " << b.err);
        CHECK(b.exit_code == 2);
        CHECK_FALSE(b.err.empty());
        if (bad[0] == "--fill")
            CHECK_THAT(b.err, Catch::Contains(bad.size() == 2 ? "'funnel'" : "--fall-s"));
    }
    fs::remove_all(dir);
}

TEST_CASE(
    "simulate: a DEM trial through the real pipeline, its analysed Q equals the DEM's own flux") {
    // DEM -> balance model -> simulated balance on a pty -> driver -> database -> analysis.
    // Three seeds. Each analysed Q within 1.5 % of the DEM's M(t) slope over the same interval
    // (mapped back by the opening, the fall and the filter's lag), their mean within 1 %: the
    // stream's impact force (Q v / g on the reading) follows the flux's fluctuations at the
    // window's ends, which the DEM's slope does not see (measured: -0.8, -0.2, +0.3 %).
    auto dir = test::temp_dir();
    auto db_path = dir + "/sim.db";
    double sum = 0, q_seed1_pty = 0;
    for (int seed = 1; seed <= 3; ++seed) {
        auto r = run({bin(),
                      "simulate",
                      "--db",
                      db_path,
                      "--grains",
                      "600",
                      "--D",
                      "10",
                      "--silo-d",
                      "24",
                      "--discharge-s",
                      "3",
                      "--threads",
                      "2",
                      "--quiet",
                      "--drop-height-mm",
                      "50",
                      "--seed",
                      std::to_string(seed),
                      "--json"},
                     std::chrono::seconds(
                         600));  // about 30 s on an idle 2-core machine; far more when loaded
        INFO(r.err);
        REQUIRE(r.exit_code == 0);
        auto j = nlohmann::json::parse(r.out);
        double q = j["trial"]["Q_kg_s"], dem = j["dem_flux_same_interval_kg_s"];
        INFO("seed " << seed << ": " << q << " vs " << dem);
        // The run's three slices through the axis, stored with the trial for the dashboard.
        CHECK(j["pictures"] == nlohmann::json::array({"slice_opening", "slice_mid", "slice_end"}));
        CHECK(q == Approx(dem).epsilon(0.015));
        sum += q / dem - 1;
        if (seed == 1) q_seed1_pty = q;
    }
    CHECK(std::abs(sum / 3) < 0.01);
    // Seed 1 again through the memory stream on a simulated clock: the same lines as through
    // the pty, stamped at their slots instead of on arrival. Its Q meets the DEM's own flux as
    // closely as the pty's (the arrival jitter can move a sample across the window's edge, which
    // shifts Q by a few tenths of a percent either way).
    auto m = run({bin(),
                  "simulate",
                  "--db",
                  db_path,
                  "--grains",
                  "600",
                  "--D",
                  "10",
                  "--silo-d",
                  "24",
                  "--discharge-s",
                  "3",
                  "--threads",
                  "2",
                  "--quiet",
                  "--drop-height-mm",
                  "50",
                  "--seed",
                  "1",
                  "--transport",
                  "memory",
                  "--no-pictures",
                  "--json"},
                 std::chrono::seconds(600));
    INFO(m.err);
    REQUIRE(m.exit_code == 0);
    auto mj = nlohmann::json::parse(m.out);
    CHECK(mj["port"] == "memory");
    CHECK(mj["pictures"].empty());
    // `trials show` lists a trial's pictures; --no-pictures stored none.
    auto shown = run({bin(), "trials", "show", "1", "--db", db_path});
    CHECK_THAT(shown.out, Catch::Contains("picture  slice_opening (1004 x "));
    CHECK_THAT(shown.out, Catch::Contains("picture  slice_end (1004 x "));
    CHECK_THAT(shown.out, Catch::Contains(" KB in the database"));
    CHECK(
        run({bin(), "trials", "show", std::to_string(mj["trial_id"].get<long>()), "--db", db_path})
            .out.find("picture ") == std::string::npos);
    CHECK(mj["trial"]["Q_kg_s"].get<double>() ==
          Approx(mj["dem_flux_same_interval_kg_s"].get<double>()).epsilon(0.015));
    CHECK(mj["trial"]["Q_kg_s"].get<double>() == Approx(q_seed1_pty).epsilon(0.015));
    {
        db::Database d(db_path, db::OpenMode::existing);
        auto lines = [&](std::int64_t trial) {
            SQLite::Statement q(d.sql(), "SELECT raw FROM samples WHERE trial_id = ? ORDER BY seq");
            q.bind(1, trial);
            std::vector<std::string> v;
            while (q.executeStep()) v.push_back(q.getColumn(0).getString());
            return v;
        };
        auto pty_lines = lines(1), mem_lines = lines(mj["trial_id"].get<std::int64_t>());
        CHECK(pty_lines.size() > 50);
        CHECK(mem_lines == pty_lines);
    }
    db::Database d(db_path, db::OpenMode::existing);
    CHECK(d.sql()
              .execAndGet(
                  "SELECT count(*) FROM trials WHERE source = 'simulation' AND seed IS NOT NULL "
                  "AND scenario_json LIKE '%\"model\":\"dem\"%'")
              .getInt() == 4);
    CHECK(d.sql().execAndGet("SELECT count(*) FROM analyses WHERE method = 'dem'").getInt() == 4);
    CHECK(d.sql()
              .execAndGet(
                  "SELECT count(*) FROM trials WHERE json_extract(scenario_json, '$.transport') = "
                  "'memory'")
              .getInt() == 1);
    // A scenario file with a bad key, and a bad value: refused, nothing recorded.
    std::ofstream(dir + "/bad.json") << R"({"d": 2, "colour": "blue"})";
    auto b = run({bin(), "simulate", "--db", db_path, "--scenario", dir + "/bad.json", "--quiet"});
    CHECK(b.exit_code == 2);
    CHECK(b.err.find("colour") != std::string::npos);
    std::ofstream(dir + "/bad2.json") << R"({"D": "wide"})";
    auto b2 =
        run({bin(), "simulate", "--db", db_path, "--scenario", dir + "/bad2.json", "--quiet"});
    CHECK(b2.exit_code == 2);
    CHECK(b2.err.find("'D' must be a number") != std::string::npos);
    std::ofstream(dir + "/bad3.json") << "{ not json";
    CHECK(run({bin(), "simulate", "--db", db_path, "--scenario", dir + "/bad3.json", "--quiet"})
              .exit_code == 2);
    CHECK(run({bin(), "simulate", "--db", db_path, "--scenario", dir + "/none.json", "--quiet"})
              .exit_code == 2);
    CHECK(d.sql().execAndGet("SELECT count(*) FROM trials").getInt() == 4);
    fs::remove_all(dir);
}

TEST_CASE(
    "a pulled USB adapter: the trial records the gap, reopens the port by its path and ends "
    "complete") {
    // sim-scale vanishes 4 s after its start for 2 s and comes back on a new pty behind the same
    // symlink, as an FTDI adapter does behind /dev/serial/by-id/. The recorder must note the
    // disconnect, open the path again with backoff, restore continuous print and go on.
    auto dir = test::temp_dir();
    auto db_path = dir + "/gap.db", link = dir + "/balance";
    test::Background scale({bin(), "sim-scale", "--flux-g-s", "100", "--open-at", "1", "--symlink",
                            link, "--unplug", "4,2"});
    scale.first_line();
    auto r = run({bin(), "acquire", "--port", link, "--db", db_path, "--quiet", "--duration", "12",
                  "--json"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    auto j = nlohmann::json::parse(r.out);
    CHECK(j["status"] == "complete");
    db::Database d(db_path, db::OpenMode::existing);
    CHECK(d.sql().execAndGet("SELECT count(*) FROM events WHERE kind = 'disconnected'").getInt() ==
          1);
    CHECK(d.sql().execAndGet("SELECT count(*) FROM events WHERE kind = 'reconnected'").getInt() ==
          1);
    // The samples: seq without holes, times increasing, one gap of about the 2 s outage plus at
    // most one backoff step (1 s), the set-up after it (about 1.2 s: drain, PV, PSN, 0M, 1U, PU)
    // and 1 s of slack for a loaded machine.
    SQLite::Statement q(d.sql(), "SELECT seq, t_s FROM samples WHERE trial_id = 1 ORDER BY seq");
    std::int64_t expect = 0;
    double last = -1, widest = 0;
    int n = 0;
    while (q.executeStep()) {
        CHECK(q.getColumn(0).getInt64() == expect++);
        double t = q.getColumn(1).getDouble();
        CHECK(t > last);
        if (last >= 0) widest = std::max(widest, t - last);
        last = t;
        ++n;
    }
    INFO("samples " << n << ", widest gap " << widest << " s");
    CHECK(widest >= 1.9);
    CHECK(widest <= 5.2);
    CHECK(n >= 70);  // 12 s at 10 Hz less the gap (82 measured)
    CHECK(n <= 101);
    // A balance that does not come back: after --give-up-after the trial ends 'interrupted',
    // with the samples from before the gap, and acquire exits 1 (it used to try for ever).
    {
        auto link2 = dir + "/gone";
        test::Background gone({bin(), "sim-scale", "--flux-g-s", "100", "--open-at", "1",
                               "--symlink", link2, "--unplug", "3,3600"});
        gone.first_line();
        const auto t0 = std::chrono::steady_clock::now();
        auto g = run({bin(), "acquire", "--port", link2, "--db", dir + "/gone.db", "--quiet",
                      "--give-up-after", "2", "--json"});
        const double took =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        INFO(g.err);
        CHECK(g.exit_code == 1);
        auto gj = nlohmann::json::parse(g.out);
        CHECK(gj["status"] == "interrupted");
        CHECK(gj["reason"].get<std::string>().find("--give-up-after 2 s") != std::string::npos);
        // About 2 s of 10 Hz lines before the device went (set-up takes about 1 s of its 3 s).
        CHECK(gj["samples"].get<int>() >= 10);
        CHECK(took < 30);  // set-up, 3 s, 2 s of backoff: far less; a loaded machine, slack
        db::Database gd(dir + "/gone.db", db::OpenMode::existing);
        CHECK(gd.sql().execAndGet("SELECT count(*) FROM samples").getInt() ==
              gj["samples"].get<int>());
        CHECK(gd.sql().execAndGet("SELECT status FROM trial_stops").getString() == "interrupted");
    }
    // Bad unplug arguments.
    auto b = run({bin(), "sim-scale", "--unplug", "4,2"});
    CHECK(b.exit_code == 2);
    CHECK(b.err.find("--symlink") != std::string::npos);
    b = run({bin(), "sim-scale", "--symlink", dir + "/x", "--unplug", "4,-1"});
    CHECK(b.exit_code == 2);
    CHECK(b.err.find("FOR > 0") != std::string::npos);
    // The other faults' bad values.
    for (const auto& [args, message] :
         std::vector<std::pair<std::vector<std::string>, std::string>>{
             {{"--junk", "2"}, "junk probability must be 0 to 1, not 2"},
             {{"--stall", "3"}, "--stall takes two numbers"},
             {{"--stall", "3,0"}, "a stall needs"},
             {{"--pan-off", "x,1"}, "--pan-off takes two numbers"},
             {{"--pan-off", "2,-1"}, "a pan-off needs"},
             {{"--busy", "-1,1"}, "a busy spell needs"},
             {{"--unit-switch", "3,parsec"}, "one of mg, g, kg"},
             {{"--unit-switch", "soon,kg"}, "--unit-switch takes AT,UNIT"}}) {
        std::vector<std::string> argv{bin(), "sim-scale"};
        argv.insert(argv.end(), args.begin(), args.end());
        auto e = run(argv);
        INFO(args[0] << " " << args[1] << ": " << e.err);
        CHECK(e.exit_code == 2);
        CHECK(e.err.find(message) != std::string::npos);
    }
    fs::remove_all(dir);
}

TEST_CASE("a full disk ends the trial failed with a message, every committed sample kept") {
    // A 1 MiB tmpfs holds the database; a filler leaves about 200 KiB, which the recorder's
    // commits (about 16 KiB/s of WAL at 10 Hz) use up in seconds. Mounting needs root: where
    // it cannot be done (a developer's account) the test says so and does not run; CI is root.
    auto dir = test::temp_dir();
    auto mnt = dir + "/small";
    fs::create_directories(mnt);
    if (run({"/bin/mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", mnt}).exit_code != 0) {
        fs::remove_all(dir);
        SILOFLUX_SKIP("cannot mount a tmpfs here (it needs root): the full-disk test did not run");
    }
    struct Unmount {
        std::string m;
        ~Unmount() { run({"/bin/umount", m}); }
    } unmount{mnt};
    auto db_path = mnt + "/full.db";
    REQUIRE(run({bin(), "catalog", "load-paper", "--db", db_path}).exit_code == 0);
    auto leave_free = [&](std::uintmax_t bytes) {
        fs::remove(mnt + "/filler");
        auto space = fs::space(mnt);
        auto filler_bytes = space.available > bytes ? space.available - bytes : 0;
        std::ofstream filler(mnt + "/filler", std::ios::binary);
        std::string block(4096, 'x');
        for (std::uintmax_t k = 0; k + 4096 <= filler_bytes; k += 4096)
            filler.write(block.data(), 4096);
    };
    test::Background scale({bin(), "sim-scale", "--flux-g-s", "100"});
    auto port = scale.first_line();
    // Less room than the recorder's reserve: no trial is started, and it says why.
    leave_free(100 * 1024);
    auto no =
        run({bin(), "acquire", "--port", port, "--db", db_path, "--quiet", "--duration", "5"});
    CHECK(no.exit_code == 1);
    CHECK(no.err.find("less than 256 KiB free") != std::string::npos);
    {
        db::Database d(db_path, db::OpenMode::existing);
        CHECK(d.sql().execAndGet("SELECT count(*) FROM trials").getInt() == 0);
    }
    // Room for the reserve and a few hundred KiB of samples: the disk fills during the trial.
    leave_free(600 * 1024);
    auto r = run({bin(), "acquire", "--port", port, "--db", db_path, "--quiet", "--duration", "120",
                  "--json"},
                 std::chrono::seconds(180));
    INFO(r.out << r.err);
    CHECK(r.exit_code == 1);
    auto j = nlohmann::json::parse(r.out);
    CHECK(j["status"] == "failed");
    CHECK(j["reason"].get<std::string>().find("is full") != std::string::npos);
    {
        db::Database d(db_path, db::OpenMode::existing);
        CHECK(d.sql().execAndGet("PRAGMA integrity_check").getString() == "ok");
        auto stored =
            d.sql().execAndGet("SELECT count(*) FROM samples WHERE trial_id = 1").getInt();
        CHECK(stored > 10);  // the samples of the commits before the disk filled
        CHECK(stored == j["samples"].get<int>());
        CHECK(d.sql()
                  .execAndGet("SELECT sample_count FROM trial_stops WHERE trial_id = 1")
                  .getInt() == stored);
        CHECK(d.sql().execAndGet("SELECT status FROM trial_stops WHERE trial_id = 1").getString() ==
              "failed");
    }
    // The reserve file went back to the disk.
    for (const auto& e : fs::directory_iterator(mnt))
        CHECK(e.path().filename().string().find(".reserve-") == std::string::npos);
    fs::remove(mnt + "/filler");
}

TEST_CASE(
    "a mistyped --db makes no folders and no database, and an empty file is not written by a "
    "command that reads") {
    test::TempDir dir;
    const std::string csv = dir.file("m.csv");
    std::ofstream(csv) << "t_s,mass_g\n0,1\n0.1,2\n0.2,3\n";
    const std::string typo = dir.file("no/such/dir/x.db");
    auto r = run({bin(), "import", csv, "--db", typo});
    CHECK(r.exit_code == 2);
    CHECK_THAT(r.err, Catch::Contains("no folder " + dir.file("no/such/dir")));
    CHECK_FALSE(fs::exists(dir.file("no")));
    // A 0-byte file: reading commands and a command that changes a trial leave it as it is.
    const std::string empty = dir.file("empty.db");
    std::ofstream(empty).close();
    for (const std::vector<std::string>& cmd : {std::vector<std::string>{"trials", "list"},
                                                {"trials", "show", "1"},
                                                {"analyze", "--campaign"},
                                                {"trials", "exclude", "1", "--reason", "x"}}) {
        std::vector<std::string> argv = {bin()};
        argv.insert(argv.end(), cmd.begin(), cmd.end());
        argv.insert(argv.end(), {"--db", empty});
        auto e = run(argv);
        INFO(cmd[0] << " " << cmd[1] << ": " << e.err);
        CHECK(e.exit_code == 2);
        CHECK_THAT(e.err, Catch::Contains("is empty, not a siloflux database yet"));
        CHECK(fs::file_size(empty) == 0);
        CHECK_FALSE(fs::exists(empty + "-wal"));
    }
    // A command that records trials makes it one.
    auto s = run({bin(), "import", csv, "--db", empty});
    INFO(s.err);
    CHECK(s.exit_code == 0);
    CHECK(fs::file_size(empty) > 0);
}

TEST_CASE("a trial with no flow prints no Q, stores nothing and exits 1, its class kept") {
    test::TempDir dir;
    const std::string csv = dir.file("still.csv"), db = dir.file("n.db");
    {
        std::ofstream f(csv);
        f << "t_s,mass_g\n";
        for (int i = 0; i < 100; ++i)
            f << fmt::format("{:.1f},{:.2f}\n", 0.1 * i, 12.0 + 0.01 * (i % 2));
    }
    REQUIRE(run({bin(), "import", csv, "--db", db}).exit_code == 0);
    auto r = run({bin(), "analyze", "--trial", "1", "--db", db});
    CHECK(r.exit_code == 1);
    CHECK_THAT(r.out, Catch::Contains("no flow (class no_flow)") && Catch::Contains("no Q"));
    CHECK(r.out.find("Q =") == std::string::npos);
    auto j = run({bin(), "analyze", "--trial", "1", "--db", db, "--json"});
    CHECK(j.exit_code == 1);
    auto out = nlohmann::json::parse(j.out);
    CHECK(out["classification"] == "no_flow");
    CHECK(out["Q_kg_s"].is_null());
    CHECK_FALSE(out.contains("analysis_id"));
    db::Database d(db, db::OpenMode::existing);
    CHECK(d.sql().execAndGet("SELECT count(*) FROM analyses").getInt() == 0);
}

TEST_CASE("trials repeat quotes every argument for the shell, an operator named O'Brien too") {
    test::TempDir dir;
    const std::string csv = dir.file("m.csv"), db = dir.file("r.db");
    std::ofstream(csv) << "t_s,mass_g\n0,1\n0.1,2\n0.2,3\n";
    REQUIRE(
        run({bin(), "import", csv, "--db", db, "--operator", "O'Brien $HOME \"x\""}).exit_code ==
        0);
    auto r = run({bin(), "trials", "repeat", "1", "--db", db});
    REQUIRE(r.exit_code == 0);
    std::string line = r.out.substr(0, r.out.find('\n'));
    REQUIRE(line.rfind("siloflux ", 0) == 0);
    // The shell splits it back into the same words: each printed on a line of its own.
    auto words = run({"/bin/sh", "-c", "printf '%s\\n' " + line.substr(9)});
    REQUIRE(words.exit_code == 0);
    CHECK_THAT(words.out, Catch::Contains("\nO'Brien $HOME \"x\"\n"));
}

TEST_CASE("trials repeat of a simulation prints the simulate that records the same M(t) again") {
    test::TempDir dir;
    const std::string db = dir.file("s.db");
    // Flags of every kind: the DEM's, the balance model's (noise-g, open-at), a boolean, a seed.
    // Its analysis may find no flux (exit 1, the trial kept all the same): under the
    // sanitizers this small run gives no steady window. The samples are what is compared.
    const auto first =
        run({bin(),    "simulate",    "--db",         db,          "--grains",      "600",
             "--D",    "8",           "--silo-d",     "30",        "--discharge-s", "1.5",
             "--seed", "5",           "--no-recycle", "--noise-g", "0.02",          "--open-at",
             "1.5",    "--transport", "memory",       "--quiet"});
    INFO(first.out << first.err);
    REQUIRE((first.exit_code == 0 || first.exit_code == 1));
    auto r = run({bin(), "trials", "repeat", "1", "--db", db});
    INFO(r.out << r.err);
    REQUIRE(r.exit_code == 0);
    const std::string line = r.out.substr(0, r.out.find('\n'));
    CHECK(line.rfind("siloflux simulate --db ", 0) == 0);
    for (const char* part : {"--seed 5", "--no-recycle", "--noise-g 0.02", "--open-at 1.5",
                             "--transport memory", "--grains 600"})
        CHECK_THAT(line, Catch::Contains(part));
    CHECK(line.find("acquire") == std::string::npos);
    CHECK(line.find("--port") == std::string::npos);
    // Run as printed, it records the same samples: the memory transport runs on the simulated
    // clock, so the two trials agree sample by sample.
    const auto again = run({bin(), "trials", "repeat", "1", "--db", db, "--run"});
    CHECK(again.exit_code == first.exit_code);  // the same run, the same analysis
    SQLite::Database d(db);
    const auto count = [&](const char* sql) { return d.execAndGet(sql).getInt(); };
    CHECK(count("SELECT count(*) FROM trials") == 2);
    CHECK(count("SELECT count(*) FROM samples WHERE trial_id = 1") > 20);
    CHECK(count("SELECT count(*) FROM samples WHERE trial_id = 1") ==
          count("SELECT count(*) FROM samples WHERE trial_id = 2"));
    CHECK(count("SELECT count(*) FROM (SELECT seq, t_s, value FROM samples WHERE trial_id = 1 "
                "EXCEPT SELECT seq, t_s, value FROM samples WHERE trial_id = 2)") == 0);
}

TEST_CASE("demo --no-dem: each command it suggests at the end runs on the database it made") {
    test::TempDir dir;
    const std::string db = dir.file("demo.db");
    auto r = run(
        {bin(), "demo", "--db", db, "--no-dem", "--duration", "5", "--report", dir.file("report")});
    INFO(r.out << r.err);
    REQUIRE(r.exit_code == 0);
    // The suggestions are the words between backticks on the last line.
    const auto last = r.out.substr(r.out.rfind("the trials are in"));
    std::vector<std::string> suggested;
    for (auto at = last.find('`'); at != std::string::npos; at = last.find('`', at + 1)) {
        const auto end = last.find('`', at + 1);
        REQUIRE(end != std::string::npos);
        suggested.push_back(last.substr(at + 1, end - at - 1));
        at = end;
    }
    REQUIRE(suggested.size() == 3);
    CHECK(suggested[2].find(" serve ") != std::string::npos);
    suggested.pop_back();  // the server runs until stopped; the API is tested in test_serve
    for (const auto& cmd : suggested) {
        std::istringstream words(cmd);
        std::vector<std::string> argv;
        for (std::string w; words >> w;) argv.push_back(argv.empty() ? bin() : w);
        auto s = run(argv);
        INFO(cmd << " -> " << s.exit_code << "\n" << s.out << s.err);
        CHECK(s.exit_code == 0);
    }
}

TEST_CASE("acquire --tare keeps what it tared: the trial's tare_g and a tared event") {
    test::TempDir dir;
    const std::string db = dir.file("t.db");
    test::Background scale(
        {bin(), "sim-scale", "--flux-g-s", "50", "--open-at", "5", "--container-g", "412.5"});
    const auto port = scale.first_line();
    auto r =
        run({bin(), "acquire", "--port", port, "--db", db, "--duration", "1", "--quiet", "--tare"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    auto j = nlohmann::json::parse(run({bin(), "trials", "show", "1", "--db", db, "--json"}).out);
    // The simulated container, read before T (its noise is 0.01 g: two decimals, as printed).
    CHECK(j["tare_g"].get<double>() == Approx(412.5).margin(0.05));
    bool tared = false;
    for (const auto& e : j["events"])
        if (e["kind"] == "tared") {
            tared = true;
            CHECK_THAT(e["note"].get<std::string>(), Catch::Contains("g on the pan"));
        }
    CHECK(tared);
    CHECK(scale.terminate() == 0);
}

TEST_CASE("a campaign leaves curved windows out unless --accept-curved, and names each flow") {
    // Imported logger files of one grain and aperture: three steady flows, one whose flux
    // halves inside the 0.5-2 kg window (curved: not steady), one that stopped for 3 s after
    // its window and resumed (intermittent: its window is whole, so the campaign takes it).
    test::TempDir dir;
    const auto db_path = dir.file("c.db");
    REQUIRE(run({bin(), "catalog", "load-paper", "--db", db_path}).exit_code == 0);
    auto write = [&](const std::string& name, int seed, auto flux_g_s) {
        std::ofstream f(dir.file(name));
        f << "time_s,mass_g\n";
        double m = 0;
        for (int i = 0; i <= 400; ++i) {
            const double t = 0.1 * i;
            if (i > 0) m = std::min(3000.0, m + 0.1 * flux_g_s(t, m));
            // A deterministic wobble of a few hundredths of a gram: the balance's noise.
            f << fmt::format("{:.1f},{:.2f}\n", t, m + 0.03 * std::sin(1.7 * i + seed));
        }
    };
    auto steady = [](double t, double) { return t < 2 ? 0.0 : 200.0; };
    for (int k = 1; k <= 3; ++k) write(fmt::format("steady{}.csv", k), k, steady);
    write("curved.csv", 4, [](double t, double m) {
        return t < 2 ? 0.0 : m < 1000 ? 300.0 : 150.0;
    });
    write("stopped.csv", 5,
          [](double t, double) { return t < 2 || (t > 14 && t < 17) ? 0.0 : 200.0; });
    for (const char* name :
         {"steady1.csv", "steady2.csv", "steady3.csv", "curved.csv", "stopped.csv"}) {
        auto r = run({bin(), "import", dir.file(name), "--db", db_path, "--grain", "glass-2.10",
                      "--aperture", "D20.0", "--fill-kg", "3"});
        INFO(name << ": " << r.err);
        REQUIRE(r.exit_code == 0);
    }
    auto trial = [&](const char* id) {
        auto r = run({bin(), "analyze", "--db", db_path, "--trial", id, "--json", "--no-store"});
        INFO("trial " << id << ": " << r.out << r.err);
        REQUIRE(r.exit_code == 0);
        return nlohmann::json::parse(r.out);
    };
    auto plain = trial("1");
    CHECK(plain["classification"] == "drained");
    CHECK(plain["flow_end"] == "drained");
    CHECK(plain["window_basis"] == "whole window");
    auto curved = trial("4");
    CHECK(std::find(curved["flags"].begin(), curved["flags"].end(), "curved_window") !=
          curved["flags"].end());
    // The stop lies after the window: the flow is intermittent, with its clog; the window whole.
    auto stopped = trial("5");
    CHECK(stopped["classification"] == "intermittent");
    REQUIRE(stopped["clogs"].size() == 1);
    CHECK(stopped["clogs"][0]["duration_s"].get<double>() == Approx(3.0).margin(0.5));
    CHECK(stopped["window_basis"] == "whole window");
    CHECK(stopped["stops_in_window"] == 0);
    auto campaign = [&](bool accept) {
        // (One group cannot give phi_ff: the paper's is given.)
        std::vector<std::string> argv{bin(),      "analyze", "--db",   db_path,     "--campaign",
                                      "--phi-ff", "0.56",    "--json", "--no-store"};
        if (accept) argv.emplace_back("--accept-curved");
        auto r = run(argv);
        INFO(r.out << r.err);
        REQUIRE(r.exit_code == 0);
        return nlohmann::json::parse(r.out);
    };
    auto strict = campaign(false);
    REQUIRE(strict["groups"].size() == 1);
    CHECK(strict["groups"][0]["n"] == 4);  // the steady three and the intermittent one
    CHECK(strict["left_out"]
                ["curved window (the slope changes by more than 10 % across it: not steady; "
                 "--accept-curved takes it)"] == 1);
    CHECK(strict["params"]["accept_curved"] == false);
    auto loose = campaign(true);
    CHECK(loose["groups"][0]["n"] == 5);
    CHECK(loose["params"]["accept_curved"] == true);
    // A steady flow filed under a 5 mm aperture (it drained through 20 mm): <phi>_A far above
    // random close packing, so its group is flagged implausible, naming the trial and the cause.
    {
        write("steady4.csv", 6, steady);
        auto r = run({bin(), "import", dir.file("steady4.csv"), "--db", db_path, "--grain",
                      "glass-2.10", "--aperture", "D5.0", "--fill-kg", "3"});
        INFO(r.err);
        REQUIRE(r.exit_code == 0);
        auto j = campaign(false);
        bool seen = false;
        for (const auto& g : j["groups"]) {
            if (g["D_mm"].get<double>() != 5.0) {
                CHECK(g["implausible"].empty());
                continue;
            }
            seen = true;
            REQUIRE(g["implausible"].size() >= 1);
            const auto why = g["implausible"][0].get<std::string>();
            CHECK_THAT(why, Catch::Contains("above random close packing (0.64)") &&
                                Catch::Contains("trial 6 is likely wrong"));
        }
        CHECK(seen);
    }
    // --accept-curved is a campaign's choice, refused for one trial.
    auto bad = run({bin(), "analyze", "--db", db_path, "--trial", "1", "--accept-curved"});
    CHECK(bad.exit_code == 2);
    CHECK_THAT(bad.err, Catch::Contains("give --campaign"));
}

TEST_CASE(
    "a 10 Hz logger file of a fast flow is analysed: its steady stretch, flagged short_flow") {
    // The paper's largest apertures: 3, 4 and 6 kg/s drain a 6 kg fill in 2, 1.5 and 1 s. The
    // 0.5-2 kg window then holds 2-5 samples; it used to fail with "no window with at least 5
    // samples". Through import and analyze, as a student with such a file would.
    test::TempDir dir;
    const auto db_path = dir.file("fast.db");
    for (double Q : {3.0, 4.0, 6.0}) {
        const auto file = dir.file(fmt::format("fast{}.csv", Q));
        {
            std::ofstream f(file);
            f << "time_s,mass_kg\n";
            for (int i = 0; i <= 80; ++i) {
                const double t = 0.1 * i, flow = std::max(0.0, t - 2.0);
                const double m = std::min(6.0, Q * flow) + 1e-5 * std::sin(2.3 * i);
                f << fmt::format("{:.1f},{:.5f}\n", t, m);
            }
        }
        auto im = run({bin(), "import", file, "--db", db_path, "--fill-kg", "6", "--json"});
        INFO(im.err);
        REQUIRE(im.exit_code == 0);
        const auto id = std::to_string(nlohmann::json::parse(im.out)["trial_id"].get<long>());
        auto an = run({bin(), "analyze", "--db", db_path, "--trial", id, "--json", "--no-store"});
        INFO("Q = " << Q << ": " << an.out << an.err);
        REQUIRE(an.exit_code == 0);
        auto j = nlohmann::json::parse(an.out);
        CHECK(j["window"]["rule"] == "steady-stretch");
        CHECK(j["window_basis"] == "steady stretch");
        CHECK(std::find(j["flags"].begin(), j["flags"].end(), "short_flow") != j["flags"].end());
        CHECK(j["classification"] == "drained");
        // A straight flow with 0.01 g of wobble: Q to 0.1 %, inside its interval.
        CHECK(j["Q_kg_s"].get<double>() == Approx(Q).epsilon(0.001));
        CHECK(std::abs(j["Q_kg_s"].get<double>() - Q) <= j["Q_ci95_kg_s"].get<double>());
    }
}

TEST_CASE("sync through the CLI: counts in words, again nothing, a refused trial exits 1") {
    auto dir = test::temp_dir();
    {
        std::ofstream f(dir + "/a.csv");
        f << "t_s,mass_g\n0,0\n1,10\n2,20\n3,30\n";
    }
    const auto rig = dir + "/rig.db", lab = dir + "/lab.db";
    REQUIRE(run({bin(), "import", dir + "/a.csv", "--db", rig}).exit_code == 0);
    auto r = run({bin(), "sync", rig, "--into", lab});
    INFO(r.out << r.err);
    CHECK(r.exit_code == 0);
    CHECK_THAT(r.out, Catch::Contains("1 trial inserted, 0 already there"));
    r = run({bin(), "sync", rig, "--into", lab, "--json"});
    CHECK(r.exit_code == 0);
    auto j = nlohmann::json::parse(r.out);
    REQUIRE(j.size() == 1);
    CHECK(j[0]["state"] == "identical");
    // The same uid with other samples in the lab: refused, exit 1, the lab's trial untouched.
    {
        db::Database d(lab, db::OpenMode::existing);
        d.sql().exec("UPDATE samples SET value = 11 WHERE seq = 1");
    }
    r = run({bin(), "sync", rig, "--into", lab});
    CHECK(r.exit_code == 1);
    CHECK_THAT(r.out,
               Catch::Contains("refused: trial 1 here has the same uid and other documents"));
    r = run({bin(), "sync", dir + "/none.db", "--into", lab});
    CHECK(r.exit_code == 2);
    CHECK_THAT(r.err, Catch::Contains("none.db"));
}

TEST_CASE("the computer's clock stepped an hour back and forward mid-trial: t runs on, at 10 Hz") {
    // The recorder under a wall clock the test steps (tests/fake_clock.hpp: libfaketime).
    if (auto why = test::FakeClock::unavailable()) SILOFLUX_SKIP(*why);
    auto dir = test::temp_dir();
    const auto db_path = dir + "/t.db", link = dir + "/balance";
    const test::FakeClock clock(dir);
    test::Background scale({bin(), "sim-scale", "--symlink", link, "--flux-g-s", "30"});
    scale.first_line();
    test::Background acq(clock.run(
        {bin(), "acquire", "--port", link, "--db", db_path, "--duration", "7", "--quiet"}));
    std::this_thread::sleep_for(std::chrono::milliseconds(2500));
    clock.set("-1h");
    std::this_thread::sleep_for(std::chrono::milliseconds(2500));
    clock.set("+0");
    REQUIRE(acq.wait(std::chrono::seconds(60)) == 0);
    CHECK(scale.terminate() == 0);
    db::Database d(db_path, db::OpenMode::existing);
    SQLite::Statement q(d.sql(), "SELECT t_s, wall_unix_s FROM samples ORDER BY seq");
    std::vector<double> t, wall;
    while (q.executeStep()) {
        t.push_back(q.getColumn(0).getDouble());
        wall.push_back(q.getColumn(1).getDouble());
    }
    // 7 s at 10 Hz; strictly increasing, no gap and no duplicate: every interval above 0 and
    // below 0.15 s (a missed line would make 0.2 s; a line read late on a loaded host shortens
    // the next interval, never below 0), their mean 0.1 s within 1 %, the wall times with them.
    REQUIRE(t.size() >= 68);
    for (std::size_t i = 1; i < t.size(); ++i) {
        INFO("sample " << i << ": t " << t[i - 1] << " -> " << t[i]);
        CHECK(t[i] > t[i - 1]);
        CHECK(t[i] - t[i - 1] < 0.15);
        CHECK(wall[i] - wall[i - 1] == Approx(t[i] - t[i - 1]).margin(1e-6));
    }
    CHECK((t.back() - t.front()) / static_cast<double>(t.size() - 1) == Approx(0.1).epsilon(0.01));
    // The steps were noticed: one back and one forward, each of an hour.
    SQLite::Statement e(d.sql(),
                        "SELECT note FROM events WHERE kind = 'wall_clock_stepped' ORDER "
                        "BY t_s");
    std::vector<std::string> notes;
    while (e.executeStep()) notes.push_back(e.getColumn(0).getString());
    REQUIRE(notes.size() == 2);
    CHECK_THAT(notes[0], Catch::Contains("set back by 3600"));
    CHECK_THAT(notes[1], Catch::Contains("set forward by 3600"));

    // Replay: the trial played back on a pty and recorded again, both programs under the same
    // stepped clock. The replayed lines keep their 10 Hz and their order.
    std::vector<double> values;
    {
        SQLite::Statement v(d.sql(), "SELECT value FROM samples WHERE trial_id = 1 ORDER BY seq");
        while (v.executeStep()) values.push_back(v.getColumn(0).getDouble());
    }
    clock.set("+0");
    const auto link2 = dir + "/replayed", db2 = dir + "/replayed.db";
    test::Background player(clock.run(
        {bin(), "replay", "--db", db_path, "--trial", "1", "--to-pty", "--symlink", link2}));
    player.first_line();
    test::Background again(
        clock.run({bin(), "acquire", "--port", link2, "--db", db2, "--duration", "5", "--quiet"}));
    std::this_thread::sleep_for(std::chrono::milliseconds(2000));
    clock.set("-1h");
    std::this_thread::sleep_for(std::chrono::milliseconds(2000));
    clock.set("+0");
    REQUIRE(again.wait(std::chrono::seconds(60)) == 0);
    db::Database d2(db2, db::OpenMode::existing);
    SQLite::Statement q2(d2.sql(), "SELECT t_s, value FROM samples ORDER BY seq");
    std::vector<double> t2, v2;
    while (q2.executeStep()) {
        t2.push_back(q2.getColumn(0).getDouble());
        v2.push_back(q2.getColumn(1).getDouble());
    }
    REQUIRE(t2.size() >= 45);  // 5 s at 10 Hz, less the set-up's first slot
    for (std::size_t i = 1; i < t2.size(); ++i) {
        INFO("replayed sample " << i << ": t " << t2[i - 1] << " -> " << t2[i]);
        CHECK(t2[i] > t2[i - 1]);
        CHECK(t2[i] - t2[i - 1] < 0.15);
    }
    CHECK((t2.back() - t2.front()) / static_cast<double>(t2.size() - 1) ==
          Approx(0.1).epsilon(0.01));
    // The values are the original's, a run of them in order: none lost, none repeated (the
    // readings before the opening repeat, so the run is looked for at every start).
    REQUIRE(v2.size() <= values.size());
    bool run_found = false;
    for (std::size_t at = 0; at + v2.size() <= values.size() && !run_found; ++at)
        run_found =
            std::equal(v2.begin(), v2.end(), values.begin() + static_cast<std::ptrdiff_t>(at));
    CHECK(run_found);
}

TEST_CASE(
    "two rigs synced into one lab database, twice: the union, no duplicates, the same "
    "campaign as one database that recorded everything") {
    auto dir = test::temp_dir();
    const auto rig_a = dir + "/rig-a.db", rig_b = dir + "/rig-b.db", lab = dir + "/lab.db",
               all = dir + "/all.db";
    for (const auto& db : {rig_a, rig_b, all})
        REQUIRE(run({bin(), "catalog", "load-paper", "--db", db}).exit_code == 0);
    // Six linear discharges of glass-1.15 (Q = 10 g/s (D/8 mm)^2.5), three on each rig, each
    // also recorded into the one database that saw everything.
    int k = 0;
    for (const char* D : {"8.0", "11.9", "16.0", "8.0", "11.9", "16.0"}) {
        const double q_g_s = 10.0 * std::pow(std::stod(D) / 8.0, 2.5) * (1 + 0.01 * k);
        const auto path = dir + "/t" + std::to_string(k) + ".csv";
        {
            std::ofstream f(path);
            f << "t_s,mass_g\n";
            for (int i = 0; i < 600; ++i) {
                const double t = i / 10.0;
                f << t << "," << (t < 2 ? 0.0 : q_g_s * (t - 2)) + 0.01 * ((i * 7) % 5 - 2) << "\n";
            }
        }
        for (const auto& db : {k < 3 ? rig_a : rig_b, all})
            REQUIRE(run({bin(), "import", path, "--db", db, "--grain", "glass-1.15", "--aperture",
                         std::string("D") + D})
                        .exit_code == 0);
        ++k;
    }
    for (int pass = 0; pass < 2; ++pass)
        for (const auto& rig : {rig_a, rig_b}) {
            auto r = run({bin(), "sync", rig, "--into", lab});
            INFO(r.out << r.err);
            REQUIRE(r.exit_code == 0);
            CHECK_THAT(r.out, Catch::Contains(pass == 0 ? "3 trials inserted, 0 already there"
                                                        : "0 trials inserted, 3 already there"));
        }
    auto list = [&](const std::string& db) {
        return nlohmann::json::parse(run({bin(), "trials", "list", "--db", db, "--json"}).out);
    };
    std::set<std::string> uids;
    for (const auto& db : {rig_a, rig_b})
        for (const auto& t : list(db)) uids.insert(t["uid"].get<std::string>());
    const auto merged = list(lab);
    CHECK(merged.size() == 6);
    std::set<std::string> lab_uids;
    for (const auto& t : merged) lab_uids.insert(t["uid"].get<std::string>());
    CHECK(lab_uids == uids);  // the union, each trial once, as itself
    // The campaign read from the lab database is the one read from the database that recorded
    // every trial: the same groups, fluxes and fits, number for number.
    auto campaign = [&](const std::string& db) {
        auto r = run({bin(), "analyze", "--db", db, "--campaign", "--phi-ff", "0.56", "--json",
                      "--no-store"});
        INFO(r.err);
        REQUIRE(r.exit_code == 0);
        auto j = nlohmann::json::parse(r.out);
        nlohmann::json keep = nlohmann::json::object();
        for (auto& g : j["groups"]) g.erase("trial_ids");
        keep["groups"] = j["groups"];
        keep["fits"] = j["fits"];
        return keep;
    };
    const auto from_lab = campaign(lab), from_all = campaign(all);
    REQUIRE(from_lab["groups"].size() == 3);
    CHECK(from_lab == from_all);
}

TEST_CASE(
    "a balance at 19200 baud: acquire at 9600 names it, ports --probe and --baud auto find it") {
    test::TempDir dir;
    const auto db_path = dir.file("trials.db");
    test::Background scale({bin(), "sim-scale", "--baud", "19200", "--serial", "8033123456"});
    const auto port = scale.first_line().substr(0, scale.first_line().find(' '));
    REQUIRE(port.rfind("/dev/pts/", 0) == 0);

    // The default 9600 8N1: nothing recorded, and the message says what to type instead.
    auto r = run({bin(), "acquire", "--port", port, "--db", db_path, "--duration", "1", "--quiet",
                  "--setup-timeout", "0.5"});
    CHECK(r.exit_code == 1);
    CHECK(r.err.find("at 9600 8N1; the balance answers at 19200 8N1: use --baud 19200 (or --baud "
                     "auto)") != std::string::npos);
    CHECK_FALSE(fs::exists(db_path));

    r = run({bin(), "ports", "--probe", "--json", port});
    REQUIRE(r.exit_code == 0);
    auto j = nlohmann::json::parse(r.out);
    bool seen = false;
    for (const auto& p : j)
        if (p["device"] == port) {
            seen = true;
            REQUIRE(p["balance"].is_object());
            CHECK(p["balance"]["baud"] == 19200);
            CHECK(p["balance"]["format"] == "8N1");
            CHECK(p["balance"]["serial"] == "8033123456");
        }
    CHECK(seen);

    r = run({bin(), "acquire", "--port", port, "--db", db_path, "--duration", "2", "--quiet",
             "--baud", "auto", "--json"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    CHECK(r.err.find("serial 8033123456, at 19200 8N1") != std::string::npos);
    j = nlohmann::json::parse(r.out);
    CHECK(j["samples"].get<int>() >= 15);  // 2 s at 10 Hz, less the first and last slot
    db::Database d(db_path, db::OpenMode::existing);
    SQLite::Statement q(d.sql(), "SELECT settings_json FROM trials");
    REQUIRE(q.executeStep());
    const auto settings = nlohmann::json::parse(q.getColumn(0).getString());
    CHECK(settings["baud"] == 19200);
    CHECK(settings["format"] == "19200 8N1");

    // --baud that is neither a rate nor auto
    r = run({bin(), "acquire", "--port", port, "--db", db_path, "--baud", "fast"});
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("--baud must be a rate like 9600, or auto, not 'fast'") != std::string::npos);
}
