// Several rigs on one lab database: two simulated balances (sim-scale processes), two acquire
// processes recording them into one SQLite file at once, and this test process holding a write
// transaction for 3 s in the middle, as an import or a third rig would. Every line each balance
// sent must be stored, in order, both trials complete, no disconnect, and the waits counted.
#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <SQLiteCpp/Transaction.h>
#include <fcntl.h>
#include <unistd.h>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>

#include <filesystem>
#include <fstream>
#include <future>
#include <string>
#include <thread>
#include <vector>

#include "db/database.hpp"
#include "process.hpp"
#include "skip.hpp"

using namespace siloflux;
using siloflux::test::bin;
namespace fs = std::filesystem;

namespace {

std::vector<std::string> read_lines(const std::string& path) {
    std::ifstream f(path);
    std::vector<std::string> out;
    for (std::string l; std::getline(f, l);) out.push_back(l);
    return out;
}

struct Stored {
    std::vector<std::int64_t> seq;
    std::vector<double> t_s;
    std::vector<std::string> raw;
};

Stored samples_of(const std::string& db, std::int64_t trial) {
    SQLite::Database d(db, SQLite::OPEN_READONLY);
    SQLite::Statement q(d, "SELECT seq, t_s, raw FROM samples WHERE trial_id = ? ORDER BY seq");
    q.bind(1, trial);
    Stored s;
    while (q.executeStep()) {
        s.seq.push_back(q.getColumn(0).getInt64());
        s.t_s.push_back(q.getColumn(1).getDouble());
        s.raw.push_back(q.getColumn(2).getString());
    }
    return s;
}

int count(const std::string& db, const std::string& sql) {
    SQLite::Database d(db, SQLite::OPEN_READONLY);
    return d.execAndGet(sql).getInt();
}

void two_rigs(const std::string& serial_a, const std::string& serial_b) {
    auto dir = test::temp_dir();
    const std::string db = dir + "/lab.db";
    const std::string log_a = dir + "/a.sent", log_b = dir + "/b.sent";
    // The balances run until they are told to stop, so that each writes its log of lines sent.
    test::Background scale_a(
        {bin(), "sim-scale", "--serial", serial_a, "--seed", "1", "--sent-log", log_a});
    test::Background scale_b(
        {bin(), "sim-scale", "--serial", serial_b, "--seed", "2", "--sent-log", log_b});
    const auto port_a = scale_a.first_line(), port_b = scale_b.first_line();
    // Both recorders start together on a database that does not exist yet.
    auto acquire = [&](const std::string& port) {
        return test::run(
            {bin(), "acquire", "--port", port, "--db", db, "--duration", "12", "--quiet", "--json"},
            std::chrono::seconds(120));
    };
    auto fa = std::async(std::launch::async, acquire, port_a);
    auto fb = std::async(std::launch::async, acquire, port_b);
    // A third process's write transaction, 3 s long, once both trials are recording.
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (std::chrono::steady_clock::now() < deadline &&
           (!fs::exists(db) || count(db, "SELECT count(*) FROM samples") < 20))
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
    std::this_thread::sleep_for(std::chrono::seconds(2));
    double held_s = 0;
    {
        SQLite::Database d(db, SQLite::OPEN_READWRITE);
        d.setBusyTimeout(10000);
        const auto t0 = std::chrono::steady_clock::now();
        SQLite::Transaction tx(d, SQLite::TransactionBehavior::IMMEDIATE);
        d.exec("UPDATE trials SET notes = notes WHERE 0");
        std::this_thread::sleep_for(std::chrono::seconds(3));
        tx.commit();
        held_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    }
    auto ra = fa.get(), rb = fb.get();
    CHECK(scale_a.terminate() == 0);
    CHECK(scale_b.terminate() == 0);
    INFO(ra.err << rb.err);
    REQUIRE(ra.exit_code == 0);
    REQUIRE(rb.exit_code == 0);
    CHECK(held_s >= 3.0);
    int waited = 0;
    for (const auto& [r, log] : {std::pair{ra, log_a}, std::pair{rb, log_b}}) {
        auto j = nlohmann::json::parse(r.out);
        CHECK(j["status"] == "complete");
        const std::int64_t id = j["trial_id"];
        auto sent = read_lines(log);
        auto got = samples_of(db, id);
        INFO("trial " << id << ": " << got.raw.size() << " samples stored, " << sent.size()
                      << " lines sent");
        // 12 s at 10 Hz (a balance process starved of CPU skips display slots: those lines were
        // never sent). It stops printing when the recorder sends 0P at the end, so at most a
        // line or two sent after the end are not the trial's.
        REQUIRE(got.raw.size() >= 100);
        REQUIRE(sent.size() >= got.raw.size());
        CHECK(sent.size() - got.raw.size() <= 2);
        for (std::size_t i = 0; i < got.raw.size(); ++i) {
            INFO("sample " << i);
            CHECK(got.seq[i] == static_cast<std::int64_t>(i));
            CHECK(got.raw[i] == sent[i]);  // every line, in the order sent, none invented
            if (i > 0) CHECK(got.t_s[i] >= got.t_s[i - 1]);
        }
        CHECK(count(db, "SELECT count(*) FROM events WHERE kind = 'disconnected' AND trial_id = " +
                            std::to_string(id)) == 0);
        if (j["lock_waits"]["count"].get<int>() > 0) {
            ++waited;
            CHECK(count(db,
                        "SELECT count(*) FROM events WHERE kind = 'database_waits' AND "
                        "trial_id = " +
                            std::to_string(id)) == 1);
        }
    }
    // Each recorder commits every second: the 3 s lock made both wait.
    CHECK(waited == 2);
    // One balance row per serial number.
    CHECK(count(db, "SELECT count(*) FROM balances") == (serial_a == serial_b ? 1 : 2));
    fs::remove_all(dir);
}

}  // namespace

TEST_CASE("two rigs on one database, distinct serial numbers, a third process locking it 3 s") {
    two_rigs("SIM-A-001", "SIM-B-002");
}

TEST_CASE("two rigs on one database, the same serial number, a third process locking it 3 s") {
    two_rigs("SIM-0000001", "SIM-0000001");
}

TEST_CASE(
    "a port has one owner: a probe and a second acquire (given the settings or finding them) are "
    "told who holds it and leave the recording whole") {
    test::TempDir dir;
    const std::string db = dir.file("lab.db");
    test::Background scale({bin(), "sim-scale", "--flux-g-s", "50", "--open-at", "0.5"});
    const auto port = scale.first_line();
    // The first acquire: 6 s at the balance's 10 Hz. Its pid is the lock's holder.
    test::Background first(
        {bin(), "acquire", "--port", port, "--db", db, "--duration", "6", "--quiet", "--json"});
    std::this_thread::sleep_for(std::chrono::seconds(2));
    const auto holder = std::to_string(first.pid());
    auto probe = test::run({bin(), "ports", "--probe", port, "--json"});
    INFO(probe.err);
    REQUIRE(probe.exit_code == 0);
    bool listed = false;
    for (const auto& p : nlohmann::json::parse(probe.out))
        if (p["device"] == port) {
            listed = true;
            REQUIRE(p.contains("in_use"));
            CHECK(std::to_string(p["in_use"]["pid"].get<long>()) == holder);
            CHECK(p["balance"].is_null());  // not probed: nothing was sent
        }
    CHECK(listed);
    auto second =
        test::run({bin(), "acquire", "--port", port, "--db", db, "--duration", "2", "--quiet"});
    CHECK(second.exit_code == 1);
    CHECK_THAT(second.err, Catch::Contains("port in use by pid " + holder) &&
                               Catch::Contains("recording trial 1"));
    // The same when the second looks for the balance's settings first: its probe is refused
    // with the same words, and sends nothing.
    auto third = test::run({bin(), "acquire", "--port", port, "--db", db, "--baud", "auto",
                            "--duration", "2", "--quiet"});
    CHECK(third.exit_code == 1);
    CHECK_THAT(third.err, Catch::Contains("port in use by pid " + holder) &&
                              Catch::Contains("recording trial 1"));
    CHECK(first.wait() == 0);
    // The first trial is whole: the balance's 10 Hz for 6 s (at least 90 %: its first line
    // comes a set-up after the start), none lost to the probe or the second acquire.
    CHECK(count(db, "SELECT count(*) FROM trials") == 1);
    CHECK(count(db, "SELECT count(*) FROM samples WHERE trial_id = 1") >= 54);
    CHECK(count(db, "SELECT count(*) FROM trial_stops WHERE status = 'complete'") == 1);
}

namespace {
// Writes `text` to the device as a second program would (root passes TIOCEXCL; others cannot).
bool write_to_device(const std::string& path, const std::string& text) {
    const int fd = ::open(path.c_str(), O_WRONLY | O_NOCTTY | O_NONBLOCK);
    if (fd < 0) return false;
    const bool ok = ::write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size());
    ::close(fd);
    return ok;
}
}  // namespace

TEST_CASE(
    "a stream that stops is noticed: an event, CP again, and rate_low when readings are "
    "missing") {
    if (::geteuid() != 0) SILOFLUX_SKIP("needs root to write to a port another process holds");
    test::TempDir dir;
    const std::string db = dir.file("s.db");
    test::Background scale({bin(), "sim-scale", "--flux-g-s", "50", "--open-at", "1"});
    const auto port = scale.first_line();
    // Once: a second program sends 0P (stop printing) 3 s into a trial of 8 s. The trial sees
    // no line for 3 intervals, says so, sends CP, and the balance prints again.
    {
        test::Background acq(
            {bin(), "acquire", "--port", port, "--db", db, "--duration", "8", "--quiet", "--json"});
        std::this_thread::sleep_for(std::chrono::seconds(3));
        REQUIRE(write_to_device(port, "0P\r\n"));
        REQUIRE(acq.wait() == 0);
    }
    // (At least one: a loaded host that holds the reader for 0.3 s is a stall too.)
    CHECK(count(db, "SELECT count(*) FROM events WHERE trial_id = 1 AND kind = 'stream_stalled'") >=
          1);
    CHECK(count(db, "SELECT count(*) FROM events WHERE trial_id = 1 AND kind = 'stream_resumed'") >=
          1);
    // At most a second lost of 8 at 10 Hz: the rate stays above 90 %, not flagged.
    CHECK(count(db, "SELECT count(*) FROM samples WHERE trial_id = 1") >= 70);
    CHECK(count(db, "SELECT count(*) FROM events WHERE trial_id = 1 AND kind = 'rate_low'") == 0);
    // 0P again and again for 3 s: readings are missing, the trial says rate_low and its analysis
    // carries the flag.
    {
        auto out = dir.file("a2.json");
        test::Background acq({"/bin/sh", "-c",
                              bin() + " acquire --port " + port + " --db " + db +
                                  " --duration 8 --quiet --json > " + out});
        // The spam starts once the trial has its first readings at the balance's own rate (at
        // least 1.5 s of them), whatever the set-up took: on a loaded machine under the
        // sanitizers a fixed 2 s left the trial so few that it took the spam's 5 Hz for the
        // balance's rate.
        const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(30);
        while (count(db, "SELECT count(*) FROM samples WHERE trial_id = 2") < 15) {
            REQUIRE(std::chrono::steady_clock::now() < give_up);
            std::this_thread::sleep_for(std::chrono::milliseconds(100));
        }
        for (int i = 0; i < 15; ++i) {
            write_to_device(port, "0P\r\n");
            std::this_thread::sleep_for(std::chrono::milliseconds(200));
        }
        REQUIRE(acq.wait() == 0);
        std::ifstream f(out);
        auto j = nlohmann::json::parse(f);
        CHECK(j["rate_low"] == true);
        CHECK(j["expected_hz"].get<double>() == Approx(10).epsilon(0.05));  // the balance's 10 Hz
        CHECK(j["status"] == "complete");
    }
    auto an = test::run({bin(), "analyze", "--trial", "2", "--db", db, "--json", "--no-store"});
    auto flags = nlohmann::json::parse(an.out)["flags"];
    CHECK(std::find(flags.begin(), flags.end(), "rate_low") != flags.end());
}
