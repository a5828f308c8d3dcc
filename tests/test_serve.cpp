// `siloflux serve`: its JSON API against what `trials list` reports, its answers to bad requests,
// that it never writes, and the live stream of a trial being recorded (latency and a client that
// never reads). The pages themselves are tested in a browser: tests/web/dashboard.test.mjs.
#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <fmt/format.h>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <thread>

#include "db/database.hpp"
#include "db/pictures.hpp"
#include "db/trials.hpp"
#include "fake_clock.hpp"
#include "pipeline/dem_runner.hpp"
#include "process.hpp"
#include "report/report.hpp"
#include "skip.hpp"

using namespace siloflux;
using nlohmann::json;
using test::bin;
using test::run;
namespace fs = std::filesystem;

namespace {

struct HttpResult {
    int status = 0;
    std::string headers, body;
};

// A connection to addr:port, from the address `from` when given (another loopback address: the
// server tells clients apart by address).
int connect_from(const char* addr, int port, const char* from = nullptr) {
    int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    REQUIRE(fd >= 0);
    if (from) {
        sockaddr_in s{};
        s.sin_family = AF_INET;
        REQUIRE(::inet_pton(AF_INET, from, &s.sin_addr) == 1);
        REQUIRE(::bind(fd, reinterpret_cast<sockaddr*>(&s), sizeof s) == 0);
    }
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<std::uint16_t>(port));
    REQUIRE(::inet_pton(AF_INET, addr, &a.sin_addr) == 1);
    REQUIRE(::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0);
    return fd;
}

void send_all(int fd, const std::string& s) {
    std::size_t off = 0;
    while (off < s.size()) {
        auto n = ::send(fd, s.data() + off, s.size() - off, MSG_NOSIGNAL);
        REQUIRE(n > 0);
        off += static_cast<std::size_t>(n);
    }
}

// One request to addr:port on its own connection (Connection: close) with extra header lines,
// read to the end.
HttpResult request_with(const char* addr, int port, const std::string& target,
                        const std::string& headers, const std::string& method = "GET") {
    int fd = connect_from(addr, port);
    send_all(fd, method + " " + target + " HTTP/1.1\r\nHost: lab\r\n" + headers +
                     "Connection: close\r\n\r\n");
    std::string all;
    char buf[65536];
    for (;;) {
        pollfd p{fd, POLLIN, 0};
        REQUIRE(::poll(&p, 1, 20000) == 1);
        auto n = ::recv(fd, buf, sizeof buf, 0);
        if (n <= 0) break;
        all.append(buf, static_cast<std::size_t>(n));
    }
    ::close(fd);
    HttpResult r;
    auto end = all.find("\r\n\r\n");
    REQUIRE(end != std::string::npos);
    r.headers = all.substr(0, end);
    r.body = all.substr(end + 4);
    r.status = std::stoi(all.substr(9, 3));
    return r;
}

int connect_to(int port) { return connect_from("127.0.0.1", port); }

// One request on its own connection (Connection: close), read to the end.
HttpResult request(int port, const std::string& target, const std::string& method = "GET") {
    return request_with("127.0.0.1", port, target, "", method);
}

json get_json(int port, const std::string& target) {
    auto r = request(port, target);
    INFO(target << ": " << r.status << " " << r.body);
    REQUIRE(r.status == 200);
    return json::parse(r.body);
}

std::string file_bytes(const std::string& path) {
    std::ifstream f(path, std::ios::binary);
    std::ostringstream s;
    s << f.rdbuf();
    return s.str();
}

// Three imported trials of glass-1.15 (D 8, 11.9 and 16 mm), linear discharges.
void make_database(const std::string& dir, const std::string& db) {
    REQUIRE(run({bin(), "catalog", "load-paper", "--db", db}).exit_code == 0);
    int k = 0;
    for (const char* D : {"8.0", "11.9", "16.0"}) {
        double q_g_s = 10.0 * std::pow(std::stod(D) / 8.0, 2.5);
        std::string path = dir + "/t" + std::to_string(k++) + ".csv";
        std::ofstream f(path);
        f << "t_s,mass_g\n";
        for (int i = 0; i < 900; ++i) {
            double t = i / 10.0;
            f << t << "," << (t < 2 ? 0.0 : q_g_s * (t - 2)) + 0.01 * ((i * 7) % 5 - 2) << "\n";
        }
        f.close();
        REQUIRE(run({bin(), "import", path, "--db", db, "--grain", "glass-1.15", "--aperture",
                     std::string("D") + D})
                    .exit_code == 0);
    }
}

double now_unix() {
    return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch())
        .count();
}

// Reads server-sent events from `fd` until `on_event(name, data, received_unix_s)` returns false,
// the stream ends or the deadline passes. Returns false on the deadline.
template <class F>
bool read_events(int fd, std::chrono::seconds limit, F on_event) {
    std::string buf;
    const auto deadline = std::chrono::steady_clock::now() + limit;
    while (std::chrono::steady_clock::now() < deadline) {
        pollfd p{fd, POLLIN, 0};
        if (::poll(&p, 1, 200) != 1) continue;
        char chunk[65536];
        auto n = ::recv(fd, chunk, sizeof chunk, 0);
        if (n <= 0) return true;
        const double got = now_unix();
        buf.append(chunk, static_cast<std::size_t>(n));
        for (auto end = buf.find("\n\n"); end != std::string::npos; end = buf.find("\n\n")) {
            std::string ev = buf.substr(0, end);
            buf.erase(0, end + 2);
            auto e = ev.find("event: "), d = ev.find("data: ");
            if (e == std::string::npos || d == std::string::npos) continue;
            auto name = ev.substr(e + 7, ev.find('\n', e) - e - 7);
            if (!on_event(name, json::parse(ev.substr(d + 6, ev.find('\n', d) - d - 6)), got))
                return true;
        }
    }
    return false;
}

struct Server {
    std::unique_ptr<test::Background> proc;
    int port = 0;
    // `prefix`: a command the server runs under (env with LD_PRELOAD, say).
    explicit Server(const std::vector<std::string>& extra,
                    const std::vector<std::string>& prefix = {}) {
        std::vector<std::string> argv = prefix;
        for (const auto& a :
             {bin(), std::string("serve"), std::string("--listen"), std::string("127.0.0.1:0")})
            argv.push_back(a);
        argv.insert(argv.end(), extra.begin(), extra.end());
        proc = std::make_unique<test::Background>(argv);
        auto line = proc->first_line();
        std::smatch m;
        REQUIRE(std::regex_search(line, m, std::regex(R"(127\.0\.0\.1:(\d+)/)")));
        port = std::stoi(m[1]);
    }
};

// The one trial being recorded, once the server lists it (10 s at most).
int recording_trial(int port) {
    json live;
    for (int i = 0; i < 100 && live.empty(); ++i) {
        live = get_json(port, "/api/trials?status=recording");
        if (live.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    REQUIRE(live.size() == 1);
    return live[0]["id"];
}

}  // namespace

TEST_CASE("serve: the API reports trials exactly as trials list, samples decimated, never writes") {
    auto dir = test::temp_dir();
    auto db = dir + "/t.db";
    make_database(dir, db);
    REQUIRE(run({bin(), "analyze", "--db", db, "--trial", "2"}).exit_code == 0);  // a stored record
    const auto db_before = file_bytes(db), wal_before = file_bytes(db + "-wal");
    Server s({"--db", db});

    // The list and a filter: the same JSON as the CLI.
    auto listed = json::parse(run({bin(), "trials", "list", "--db", db, "--json"}).out);
    CHECK(get_json(s.port, "/api/trials") == listed);
    auto big =
        json::parse(run({bin(), "trials", "list", "--db", db, "--json", "--D-min", "11"}).out);
    CHECK(big.size() == 2);
    CHECK(get_json(s.port, "/api/trials?D_min=11") == big);
    CHECK(get_json(s.port, "/api/trials?grain=glass-1.15&status=complete").size() == 3);

    // One trial: its record, the analysis with its window, the fit over it.
    auto t = get_json(s.port, "/api/trials/2");
    CHECK(t["id"] == 2);
    CHECK(t["analysis"]["ok"] == true);
    const double q = t["analysis"]["Q_kg_s"];
    CHECK(q == Approx(10.0 * std::pow(11.9 / 8.0, 2.5) / 1000).epsilon(1e-3));  // the CSV's slope
    CHECK(t["fit"]["slope_kg_s"].get<double>() ==
          Approx(q).epsilon(1e-6));  // both are OLS over the window
    CHECK(t["fit"]["t_s"][0].get<double>() >= t["analysis"]["window"]["t0_s"].get<double>());
    CHECK(!t["fit"]["residuals"]["r_g"].empty());
    auto other = get_json(s.port, "/api/trials/2?window_kg=0.3,1.5");
    CHECK(other["analysis"]["window"]["m0_kg"].get<double>() < 0.31);

    // Samples: all of them, or at most `max` with the first and the last kept.
    auto all = get_json(s.port, "/api/trials/1/samples");
    CHECK(all["total"] == 900);
    CHECK(all["t_s"].size() == 900);
    CHECK(all["last_seq"].is_number());
    auto few = get_json(s.port, "/api/trials/1/samples?max=50");
    CHECK(few["t_s"].size() <= 50);
    CHECK(few["t_s"].size() >= 45);
    CHECK(few["t_s"].front() == all["t_s"].front());
    CHECK(few["t_s"].back() == all["t_s"].back());
    CHECK(few["m_g"].back() == all["m_g"].back());

    // Stored analysis records, and the campaign.
    auto recs = get_json(s.port, "/api/trials/2/analyses");
    REQUIRE(recs.size() == 1);
    CHECK(recs[0]["method"] == "flux-window");
    auto c = get_json(s.port, "/api/campaign?phi_ff=0.56");
    CHECK(c["ok"] == true);
    CHECK(c["groups"].size() == 3);
    CHECK(c["phi_ff"]["method"] == "given");
    CHECK(!c["curves"].empty());

    // The front end's files, and nothing else on disk.
    auto index = request(s.port, "/");
    CHECK(index.status == 200);
    CHECK(index.body.find("<title>siloflux</title>") != std::string::npos);
    CHECK(request(s.port, "/vendor/uPlot.iife.min.js").status == 200);
    for (const char* evil : {"/../../../../etc/passwd", "/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
                             "/vendor/../../CMakeCache.txt", "//etc/passwd", "/index.html%00.js",
                             "/api/../../etc/passwd"}) {
        auto r = request(s.port, evil);
        INFO(evil << " -> " << r.status << " " << r.body);
        CHECK((r.status == 404 || r.status == 400));
        CHECK(r.body.find("root:") == std::string::npos);
    }

    // Nothing was written: the database and its WAL are byte for byte what they were.
    CHECK(file_bytes(db) == db_before);
    CHECK(file_bytes(db + "-wal") == wal_before);
    CHECK(s.proc->terminate() == 0);
    fs::remove_all(dir);
}

TEST_CASE("serve: bad requests answer 400, 404 or 405 with a message naming the value") {
    auto dir = test::temp_dir();
    auto db = dir + "/t.db";
    make_database(dir, db);
    Server s({"--db", db});
    struct Bad {
        const char* target;
        int status;
        const char* needle;
    };
    for (const auto& b : std::vector<Bad>{
             {"/api/trials?status=foo", 400, "'foo'"},
             {"/api/trials?D_min=abc", 400, "'abc'"},
             {"/api/trials?D_min=-3", 400, "-3"},
             {"/api/trials?colour=red", 400, "'colour'"},
             {"/api/trials?excluded=maybe", 400, "'maybe'"},
             {"/api/trials?D=%zz", 400, "escape"},
             // A trial is asked for by its id or its uid: anything else is no trial.
             {"/api/trials/x", 404, "no trial 'x'"},
             {"/api/trials/-1", 404, "no trial '-1'"},
             {"/api/trials/99", 404, "'99'"},
             {"/api/trials/1/samples?max=1", 400, "max must be a whole number from 2 to 200000"},
             {"/api/trials/1/samples?max=lots", 400, "from 2 to 200000, not 'lots'"},
             {"/api/trials/1?window_kg=2,1", 400, "window"},
             {"/api/trials/1/live?after=soon", 400, "'soon'"},
             {"/api/campaign?phi_ff=2", 400, "phi_ff"},
             {"/api/campaign?status=complete", 400, "status"},
             {"/api/nothing", 404, "/api/nothing"},
             {"/no/such/page.html", 404, "/no/such/page.html"},
         }) {
        auto r = request(s.port, b.target);
        INFO(b.target << " -> " << r.status << " " << r.body);
        CHECK(r.status == b.status);
        CHECK(r.body.find(b.needle) != std::string::npos);
        // The value is named as the request gave it, never as the command line's flag.
        CHECK(r.body.find("--") == std::string::npos);
    }
    // Each filter and window parameter named as sent: d=-1 is about d, not --d.
    for (const auto& [target, says] : std::vector<std::pair<std::string, std::string>>{
             {"/api/trials?d=-1", "d must be > 0, not -1"},
             {"/api/trials?ratio_max=0", "ratio_max must be > 0"},
             {"/api/trials?since=2026-13-01", "since '2026-13-01' is not a date"},
             {"/api/campaign?until=yesterday", "until 'yesterday' is not a date"},
             {"/api/trials/1?time_window=1", "time_window takes two numbers"},
         }) {
        auto r = request(s.port, target);
        INFO(target << " -> " << r.status << " " << r.body);
        CHECK(r.status == 400);
        CHECK_THAT(r.body, Catch::Contains(says));
        CHECK(r.body.find("--") == std::string::npos);
    }
    // The uid names the same trial as the id, in every address (docs/database.md).
    {
        const auto by_id = request(s.port, "/api/trials/1");
        REQUIRE(by_id.status == 200);
        const auto uid = nlohmann::json::parse(by_id.body)["uid"].get<std::string>();
        const auto by_uid = request(s.port, "/api/trials/" + uid);
        INFO(uid << " -> " << by_uid.status << " " << by_uid.body);
        CHECK(by_uid.status == 200);
        CHECK(by_uid.body == by_id.body);
        CHECK(request(s.port, "/api/trials/" + uid + "/samples?max=10").body ==
              request(s.port, "/api/trials/1/samples?max=10").body);
    }
    auto post = request(s.port, "/api/trials", "POST");
    CHECK(post.status == 405);
    CHECK(post.headers.find("Allow: GET, HEAD") != std::string::npos);
    // HEAD: GET's status and headers, its length too, and no body (a page, the API, a stream).
    for (const char* target : {"/", "/api/trials", "/api/trials/99", "/favicon.svg"}) {
        const auto get = request(s.port, target), head = request(s.port, target, "HEAD");
        INFO(target << ": " << head.status << "\n" << head.headers);
        CHECK(head.status == get.status);
        CHECK(head.body.empty());
        CHECK_THAT(head.headers,
                   Catch::Contains(fmt::format("Content-Length: {}", get.body.size())));
    }
    {
        const auto live = request(s.port, "/api/trials/1/live", "HEAD");
        CHECK(live.status == 200);
        CHECK_THAT(live.headers, Catch::Contains("text/event-stream"));
        CHECK(live.body.empty());
    }
    // The page names its icon, which is served: no 404 in the browser's console.
    CHECK_THAT(request(s.port, "/").body, Catch::Contains("href=\"favicon.svg\""));
    const auto icon = request(s.port, "/favicon.svg");
    CHECK(icon.status == 200);
    CHECK_THAT(icon.headers, Catch::Contains("image/svg+xml"));
    CHECK(request(s.port, "/api/trials/1", "DELETE").status == 405);
    // A malformed request line gets no answer and harms nothing: the next request is served.
    {
        int fd = connect_to(s.port);
        send_all(fd, "NONSENSE\r\n\r\n");
        ::close(fd);
    }
    CHECK(request(s.port, "/api/trials").status == 200);
    CHECK(s.proc->terminate() == 0);

    // The command's own bad arguments: exit code 2 and the value named; a busy port: 1.
    for (const auto& [args, needle] : std::vector<std::pair<std::vector<std::string>, std::string>>{
             {{"--db", db, "--listen", "nowhere"}, "'nowhere'"},
             {{"--db", db, "--listen", "127.0.0.1:99999"}, "'99999'"},
             {{"--db", db, "--listen", "localhostt:80"}, "'localhostt'"},
             {{"--db", dir + "/missing.db"}, "missing.db"},
             {{"--db", db, "--assets", dir + "/nope"}, "nope"},
             {{"--db", db, "--threads", "0"}, "--threads"},
             {{"--db", db, "--poll", "0"}, "--poll"}}) {
        std::vector<std::string> argv{bin(), "serve"};
        argv.insert(argv.end(), args.begin(), args.end());
        auto r = run(argv);
        INFO(r.err);
        CHECK(r.exit_code == 2);
        CHECK(r.err.find(needle) != std::string::npos);
    }
    Server holder({"--db", db});
    auto busy =
        run({bin(), "serve", "--db", db, "--listen", "127.0.0.1:" + std::to_string(holder.port)});
    INFO(busy.err);
    CHECK(busy.exit_code == 1);
    CHECK(busy.err.find(std::to_string(holder.port)) != std::string::npos);
    // A host given by name, and port 0 (any free port): served, on its IPv4 address.
    {
        test::Background named({bin(), "serve", "--db", db, "--listen", "localhost:0"});
        auto line = named.first_line();
        INFO(line);
        std::smatch m;
        REQUIRE(std::regex_search(line, m, std::regex(R"(http://localhost:(\d+)/)")));
        CHECK(request(std::stoi(m[1]), "/api/trials").status == 200);
        CHECK(named.terminate() == 0);
    }
    fs::remove_all(dir);
}

TEST_CASE(
    "serve: a trial being recorded streams every sample in order, and a stuck client slows "
    "nothing") {
    auto dir = test::temp_dir();
    auto db = dir + "/t.db";
    REQUIRE(run({bin(), "catalog", "load-paper", "--db", db}).exit_code == 0);
    auto link = dir + "/balance";
    test::Background scale(
        {bin(), "sim-scale", "--symlink", link, "--flux-g-s", "40", "--open-at", "1"});
    scale.first_line();
    test::Background acq(
        {bin(), "acquire", "--port", link, "--db", db, "--duration", "10", "--quiet"});
    Server s({"--db", db, "--poll", "0.1"});
    const int id = recording_trial(s.port);
    const std::string target = "/api/trials/" + std::to_string(id) + "/live";

    // A client that asks for the stream and then never reads, with a tiny receive buffer.
    int stuck = connect_to(s.port);
    int small = 1024;
    ::setsockopt(stuck, SOL_SOCKET, SO_RCVBUF, &small, sizeof small);
    send_all(stuck, "GET " + target + " HTTP/1.1\r\nHost: x\r\n\r\n");

    // A client that reads: every sample once, in order, each soon after it was read.
    int fd = connect_to(s.port);
    send_all(fd, "GET " + target + " HTTP/1.1\r\nHost: x\r\n\r\n");
    std::vector<long> seqs;
    double worst = 0;
    bool ended = false;
    CHECK(read_events(fd, std::chrono::seconds(60),
                      [&](const std::string& name, const json& d, double got) {
                          if (name == "samples")
                              for (std::size_t i = 0; i < d["seq"].size(); ++i) {
                                  seqs.push_back(d["seq"][i]);
                                  worst = std::max(worst, got - d["wall_unix_s"][i].get<double>());
                              }
                          ended = ended || name == "end";
                          return !ended;
                      }));
    ::close(fd);
    ::close(stuck);
    REQUIRE(ended);
    CHECK(acq.terminate() == 0);
    auto t =
        json::parse(run({bin(), "trials", "show", std::to_string(id), "--db", db, "--json"}).out);
    CHECK(t["status"] == "complete");
    // 10 s at 10 Hz: the stuck client did not hold the recorder back (a missed line or two at the
    // edges of the duration is the balance's timing, not the server's).
    CHECK(t["samples"].get<int>() >= 95);
    REQUIRE(seqs.size() == t["samples"].get<std::size_t>());
    for (std::size_t i = 1; i < seqs.size(); ++i) CHECK(seqs[i] == seqs[i - 1] + 1);
    // A sample waits for the recorder's commit (every 1 s), then for the server's look (0.1 s).
    INFO("worst time from the balance's reading to the client: " << worst << " s");
    CHECK(worst < 2.0);
    CHECK(scale.terminate() == 0);
    CHECK(s.proc->terminate() == 0);
    fs::remove_all(dir);
}

TEST_CASE("serve under a wall clock stepped back and forward: the live stream keeps every sample") {
    // The recorder and the server both under libfaketime, the clock stepped an hour back and
    // then forward while the trial streams: the stream must neither stall for the hour nor
    // repeat or drop a sample.
    if (auto why = test::FakeClock::unavailable()) SILOFLUX_SKIP(*why);
    auto dir = test::temp_dir();
    const auto db = dir + "/t.db", link = dir + "/balance";
    const test::FakeClock clock(dir);
    REQUIRE(run({bin(), "catalog", "load-paper", "--db", db}).exit_code == 0);
    test::Background scale({bin(), "sim-scale", "--symlink", link, "--flux-g-s", "40"});
    scale.first_line();
    test::Background acq(
        clock.run({bin(), "acquire", "--port", link, "--db", db, "--duration", "8", "--quiet"}));
    Server s({"--db", db, "--poll", "0.1"}, clock.run({}));
    const int id = recording_trial(s.port);
    int fd = connect_to(s.port);
    send_all(fd, "GET /api/trials/" + std::to_string(id) + "/live HTTP/1.1\r\nHost: x\r\n\r\n");
    std::vector<long> seqs;
    std::vector<double> ts;
    bool ended = false;
    std::thread stepper([&] {
        std::this_thread::sleep_for(std::chrono::milliseconds(2000));
        clock.set("-1h");
        std::this_thread::sleep_for(std::chrono::milliseconds(2500));
        clock.set("+0");
    });
    const bool in_time = read_events(fd, std::chrono::seconds(60),
                                     [&](const std::string& name, const json& d, double) {
                                         if (name == "samples")
                                             for (std::size_t i = 0; i < d["seq"].size(); ++i) {
                                                 seqs.push_back(d["seq"][i]);
                                                 ts.push_back(d["t_s"][i]);
                                             }
                                         ended = ended || name == "end";
                                         return !ended;
                                     });
    stepper.join();
    ::close(fd);
    CHECK(in_time);
    REQUIRE(ended);
    REQUIRE(acq.wait(std::chrono::seconds(30)) == 0);
    auto t =
        json::parse(run({bin(), "trials", "show", std::to_string(id), "--db", db, "--json"}).out);
    CHECK(t["status"] == "complete");
    // Every sample of the trial once, in order, its t strictly increasing at 10 Hz.
    REQUIRE(seqs.size() == t["samples"].get<std::size_t>());
    REQUIRE(seqs.size() >= 75);  // 8 s at 10 Hz, less the edges
    for (std::size_t i = 1; i < seqs.size(); ++i) {
        INFO("sample " << i);
        CHECK(seqs[i] == seqs[i - 1] + 1);
        CHECK(ts[i] > ts[i - 1]);
        CHECK(ts[i] - ts[i - 1] < 0.15);
    }
    CHECK(scale.terminate() == 0);
    CHECK(s.proc->terminate() == 0);
    fs::remove_all(dir);
}

TEST_CASE("serve: a committed sample reaches the live stream within 1 s") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/t.db";
    db::Database d(db_path, db::OpenMode::create);
    db::TrialWriter w(d, db::TrialStart{}, std::chrono::hours(1));  // commits only when told
    w.commit();
    Server s({"--db", db_path});  // the default look every 0.2 s
    int fd = connect_to(s.port);
    send_all(fd, "GET /api/trials/" + std::to_string(w.id()) + "/live HTTP/1.1\r\nHost: x\r\n\r\n");
    // Twenty samples, one commit each, 0.3 s apart; the time just before each commit is kept
    // (so the latency measured is, if anything, longer than the true one).
    std::array<std::atomic<double>, 20> committed{};
    std::thread writer([&] {
        for (int i = 0; i < 20; ++i) {
            std::this_thread::sleep_for(std::chrono::milliseconds(300));
            db::SampleRow r;
            r.seq = i;
            r.t_s = i * 0.3;
            r.wall_unix_s = now_unix();
            r.value = i;
            r.unit = "g";
            r.raw = "x";
            committed[static_cast<std::size_t>(i)] = now_unix();
            w.add_sample(r);
            w.commit();
        }
    });
    std::vector<double> latency;
    read_events(fd, std::chrono::seconds(30),
                [&](const std::string& name, const json& ev, double got) {
                    if (name == "samples")
                        for (const auto& q : ev["seq"])
                            latency.push_back(got - committed[q.get<std::size_t>()]);
                    return latency.size() < 20;
                });
    writer.join();
    // The balance's load state in the status events: overload from its event to its end.
    std::vector<json> states;
    w.add_event(6.0, "overload", "the balance printed '-OL-'");
    w.commit();
    read_events(fd, std::chrono::seconds(10), [&](const std::string& name, const json& ev, double) {
        if (name == "status") states.push_back(ev["load_state"]);
        return states.empty() || states.back() != "overload";
    });
    w.add_event(7.0, "overload_ended", "readings again after 1.0 s (10 lines)");
    w.commit();
    read_events(fd, std::chrono::seconds(10), [&](const std::string& name, const json& ev, double) {
        if (name == "status") states.push_back(ev["load_state"]);
        return !states.back().is_null();
    });
    REQUIRE(states.size() >= 2);
    CHECK(std::find(states.begin(), states.end(), json("overload")) != states.end());
    CHECK(states.back().is_null());
    ::close(fd);
    w.finish({db::TrialStatus::complete, "", 20, 0});
    REQUIRE(latency.size() == 20);
    std::sort(latency.begin(), latency.end());
    INFO("from commit to client: median " << latency[10] << " s, worst " << latency.back() << " s");
    CHECK(latency.back() < 1.0);  // the requirement; the server looks every 0.2 s
    CHECK(s.proc->terminate() == 0);
    fs::remove_all(dir);
}

TEST_CASE(
    "a database in a folder that may not be written: read by the commands that only read, refused "
    "by those that write") {
    // As a user without root's override of permissions (root writes anywhere): nobody, through
    // setpriv, or this user where the test does not run as root.
    auto dir = test::temp_dir();
    auto db = dir + "/archive/lab.db";
    fs::create_directories(dir + "/archive");
    make_database(dir, db);
    REQUIRE(run({bin(), "analyze", "--db", db, "--trial", "2"}).exit_code == 0);
    // The binary where nobody may run it (with the dashboard's files beside it, where serve
    // looks for them), and a folder nobody may write the report into.
    const std::string exe = dir + "/bin/siloflux", out = dir + "/out";
    fs::create_directories(dir + "/bin");
    fs::copy_file(bin(), exe);
    fs::create_directories(dir + "/share/siloflux");
    fs::copy(fs::path(bin()).parent_path().parent_path() / "share" / "siloflux" / "web",
             dir + "/share/siloflux/web", fs::copy_options::recursive);
    fs::create_directories(out);
    fs::permissions(out, fs::perms::all);
    fs::permissions(dir, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec |
                             fs::perms::others_read | fs::perms::others_exec);
    REQUIRE_FALSE(fs::exists(db + "-wal"));  // closed cleanly: no write-ahead log left
    fs::permissions(db, fs::perms::owner_read | fs::perms::group_read | fs::perms::others_read);
    fs::permissions(dir + "/archive", fs::perms::owner_read | fs::perms::owner_exec |
                                          fs::perms::group_read | fs::perms::group_exec |
                                          fs::perms::others_read | fs::perms::others_exec);
    struct Restore {  // so that the folder can be removed
        std::string d;
        ~Restore() {
            std::error_code ec;
            fs::permissions(d, fs::perms::owner_all, fs::perm_options::add, ec);
        }
    } restore{dir + "/archive"};
    std::vector<std::string> as_user;
    if (::geteuid() == 0) {
        if (run({"/usr/bin/setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups", exe,
                 "--version"})
                .exit_code != 0)
            SILOFLUX_SKIP("cannot run the binary as nobody through setpriv here");
        as_user = {"/usr/bin/setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups"};
    }
    auto as = [&](std::vector<std::string> args) {
        std::vector<std::string> argv = as_user;
        argv.push_back(exe);
        argv.insert(argv.end(), args.begin(), args.end());
        return run(argv);
    };
    const auto bytes_before = file_bytes(db);
    for (const auto& args : std::vector<std::vector<std::string>>{
             {"trials", "list", "--db", db},
             {"trials", "show", "--db", db, "2"},
             {"trials", "export", "--db", db, "2"},
             {"trials", "coverage", "--db", db},
             {"catalog", "list", "--db", db, "grains"},
             {"analyze", "--db", db, "--trial", "2", "--no-store"},
             {"analyze", "--db", db, "--campaign", "--no-store", "--phi-ff", "0.55"},
             {"report", "--db", db, "--out", out, "--phi-ff", "0.55"}}) {
        auto r = as(args);
        INFO(args[0] << " " << args[1] << ": " << r.err);
        CHECK(r.exit_code == 0);
        CHECK_THAT(r.err, Catch::Contains("may not be written"));  // said, once
        CHECK(r.err.find("may not be written") == r.err.rfind("may not be written"));
    }
    // The dashboard serves it too.
    {
        std::vector<std::string> argv = as_user;
        argv.insert(argv.end(), {exe, "serve", "--listen", "127.0.0.1:0", "--db", db});
        test::Background server(argv);
        auto line = server.first_line();
        std::smatch m;
        REQUIRE(std::regex_search(line, m, std::regex(R"(127\.0\.0\.1:(\d+)/)")));
        auto trials = get_json(std::stoi(m[1]), "/api/trials");
        CHECK(trials.size() >= 3);
    }
    // The commands that write say why they cannot.
    for (const auto& args : std::vector<std::vector<std::string>>{
             {"analyze", "--db", db, "--trial", "2"},
             {"catalog", "silo", "--db", db, "tank", "--diameter", "100"},
             {"trials", "exclude", "--db", db, "2", "--reason", "spilled"}}) {
        auto r = as(args);
        INFO(args[0] << " " << args[1] << ": " << r.err);
        CHECK(r.exit_code == 2);
        CHECK_THAT(r.err, Catch::Contains("is read-only here"));
    }
    CHECK(file_bytes(db) == bytes_before);  // nothing written
    CHECK_FALSE(fs::exists(db + "-wal"));
    CHECK_FALSE(fs::exists(db + "-shm"));
    std::error_code ec;
    fs::permissions(dir + "/archive", fs::perms::owner_all, fs::perm_options::add, ec);
    fs::remove_all(dir, ec);
}

TEST_CASE("serve: a trial's pictures of the grains, listed with it and served as PNG") {
    // Three imported trials; the second gets the report's three slices through the axis of a
    // small made-up run, drawn and stored as `simulate` draws and stores them (that `simulate`
    // does: test_cli.cpp, test_sim_campaign.cpp; no DEM runs here, so that the sanitizers' suite
    // keeps this test cheap). The API lists them on the trial and serves each PNG as stored.
    auto dir = test::temp_dir();
    auto db = dir + "/t.db";
    make_database(dir, db);
    pipeline::DemArgs args;
    args.D_mm = 8;
    args.silo_d_mm = 20;
    args.grains = 250;
    pipeline::DemRun made;
    made.config = args.config();
    for (const auto& [name, t] : {std::pair{"opening", 0.0}, {"mid", 0.5}, {"end", 1.0}}) {
        pipeline::DemSlice sl{name, t, {}, {}, {}, {}};
        for (int row = 0; row < 4; ++row)  // a bed of discs 2 mm apart, faster towards the hole
            for (int col = 0; col < 9; ++col) {
                sl.x.push_back((-8.0 + 2.0 * col) * 1e-3);
                sl.z.push_back((1.0 + 2.0 * row) * 1e-3);
                sl.r.push_back(0.9e-3);
                sl.speed.push_back(t * (0.1 + 0.05 * (4 - std::abs(col - 4))));
            }
        made.slices.push_back(std::move(sl));
    }
    const std::int64_t id = 2, bare = 1;
    {
        db::Database d(db, db::OpenMode::existing);
        db::store_trial_pictures(d, id, report::slice_pictures(made));
    }

    // `trials show` names them.
    auto shown = run({bin(), "trials", "show", std::to_string(id), "--db", db});
    CHECK_THAT(shown.out, Catch::Contains("picture  slice_mid (1004 x "));
    CHECK_THAT(shown.out, Catch::Contains("Mid-discharge (t = 0.50 s)"));

    std::vector<std::pair<std::string, std::string>> stored;  // name, bytes
    {
        db::Database d(db, db::OpenMode::existing);
        SQLite::Statement q(d.sql(),
                            "SELECT name, data FROM trial_pictures WHERE trial_id = ? ORDER BY "
                            "rowid");
        q.bind(1, id);
        while (q.executeStep()) {
            const auto c = q.getColumn(1);
            stored.emplace_back(q.getColumn(0).getString(),
                                std::string(static_cast<const char*>(c.getBlob()),
                                            static_cast<std::size_t>(c.getBytes())));
        }
    }
    REQUIRE(stored.size() == 3);
    const auto db_before = file_bytes(db);
    Server s({"--db", db});
    auto t = get_json(s.port, "/api/trials/" + std::to_string(id));
    REQUIRE(t["pictures"].size() == 3);
    CHECK(get_json(s.port, "/api/trials/" + std::to_string(bare))["pictures"].empty());
    double t_prev = -1;
    for (std::size_t k = 0; k < 3; ++k) {
        const auto& p = t["pictures"][k];
        INFO(p.dump());
        CHECK(p["name"] == stored[k].first);
        CHECK(p["url"] == fmt::format("/api/trials/{}/pictures/{}", id, stored[k].first));
        CHECK(p["width_px"] == 1004);            // the report's 85 mm at 300 dpi
        CHECK(p["t_s"].get<double>() > t_prev);  // the opening, mid-discharge, the end
        t_prev = p["t_s"].get<double>();
        auto r = request(s.port, p["url"].get<std::string>());
        CHECK(r.status == 200);
        CHECK_THAT(r.headers, Catch::Contains("Content-Type: image/png"));
        CHECK(r.body == stored[k].second);
        CHECK(r.body.compare(0, 8, "\x89PNG\r\n\x1a\n") == 0);
        CHECK(r.body.size() > 10000);  // discs, walls, a colour bar: not an empty page
        // The height in the list is the PNG's own (IHDR, bytes 20-23, big-endian).
        std::uint32_t h = 0;
        for (int b = 20; b < 24; ++b) h = (h << 8U) | static_cast<unsigned char>(r.body[b]);
        CHECK(p["height_px"] == h);
    }
    // An unknown picture names what the trial has; an unknown trial is 404 too.
    auto none = request(s.port, fmt::format("/api/trials/{}/pictures/slice_middle", id));
    CHECK(none.status == 404);
    CHECK_THAT(none.body, Catch::Contains("no picture 'slice_middle'"));
    CHECK_THAT(none.body, Catch::Contains("slice_opening, slice_mid, slice_end"));
    CHECK(request(s.port, fmt::format("/api/trials/{}/pictures/slice_mid", bare)).status == 404);
    CHECK(request(s.port, "/api/trials/999/pictures/slice_mid").status == 404);
    CHECK(request(s.port, fmt::format("/api/trials/{}/pictures/slice_mid?x=1", id)).status == 400);
    CHECK(file_bytes(db) == db_before);
    CHECK(s.proc->terminate() == 0);
    fs::remove_all(dir);
}

TEST_CASE("serve on the lab network (127.0.0.2 stands in): nothing without the token") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/t.db";
    make_database(dir, db_path);
    const std::string token = "0123456789abcdef0123456789abcdef";
    const auto token_file = dir + "/token";
    {
        std::ofstream f(token_file);
        f << token << "\n";
    }
    fs::permissions(token_file, fs::perms::owner_read | fs::perms::owner_write);
    std::vector<std::string> argv{bin(),   "serve",  "--listen", "127.0.0.2:0",  "--db",
                                  db_path, "--poll", "0.1",      "--token-file", token_file};
    auto proc = std::make_unique<test::Background>(argv);
    const auto line = proc->first_line();
    std::smatch m;
    REQUIRE(std::regex_search(line, m, std::regex(R"(127\.0\.0\.2:(\d+)/)")));
    const int port = std::stoi(m[1]);
    const char* lab = "127.0.0.2";
    const std::string bearer = "Authorization: Bearer " + token + "\r\n";

    // Without it (or with another): 401 on every route, the page itself included.
    for (const char* target : {"/", "/app.js", "/api/trials", "/api/trials/1/live"}) {
        INFO(target);
        auto r = request_with(lab, port, target, "");
        CHECK(r.status == 401);
        CHECK_THAT(r.body, Catch::Contains("needs its access token"));
        CHECK_THAT(r.headers, Catch::Contains("WWW-Authenticate: Bearer"));
        CHECK(request_with(lab, port, target, "Authorization: Bearer " + token.substr(1) + "x\r\n")
                  .status == 401);
    }
    // With it as a bearer token: served, and still read-only.
    auto trials = request_with(lab, port, "/api/trials", bearer);
    REQUIRE(trials.status == 200);
    CHECK(json::parse(trials.body).size() == 3);
    CHECK(request_with(lab, port, "/api/trials", bearer, "POST").status == 405);
    CHECK(request_with(lab, port, "/../../etc/passwd", bearer).status == 404);
    // The cookie flow: /?token= sets it and sends the browser to /, which the cookie opens.
    auto set = request_with(lab, port, "/?token=" + token, "");
    CHECK(set.status == 303);
    CHECK_THAT(set.headers, Catch::Contains("Location: /") &&
                                Catch::Contains("Set-Cookie: siloflux_token=" + token) &&
                                Catch::Contains("HttpOnly"));
    CHECK(request_with(lab, port, "/?token=nottheone", "").status == 401);
    auto page =
        request_with(lab, port, "/", "Cookie: theme=dark; siloflux_token=" + token + "\r\n");
    CHECK(page.status == 200);
    CHECK_THAT(page.headers, Catch::Contains("text/html"));
    // A request line over 8 KB: refused, read no further.
    CHECK(request_with(lab, port, "/api/trials?x=" + std::string(9000, 'a'), bearer).status == 414);

    // 64 idle connections from one client (127.0.0.3) do not stop another's (127.0.0.4) live
    // stream: it gets every sample, in order.
    db::Database d(db_path, db::OpenMode::existing);
    db::TrialWriter w(d, db::TrialStart{}, std::chrono::hours(1));
    w.commit();
    std::vector<int> idle;
    for (int i = 0; i < 64; ++i) idle.push_back(connect_from(lab, port, "127.0.0.3"));
    int fd = connect_from(lab, port, "127.0.0.4");
    send_all(fd, "GET /api/trials/" + std::to_string(w.id()) + "/live HTTP/1.1\r\nHost: lab\r\n" +
                     bearer + "\r\n");
    std::thread writer([&] {
        for (int i = 0; i < 20; ++i) {
            std::this_thread::sleep_for(std::chrono::milliseconds(50));
            w.add_sample({i, i * 0.1, now_unix(), 1.0 * i, "g", true, "x"});
            w.commit();
        }
    });
    std::vector<long> seqs;
    read_events(fd, std::chrono::seconds(30), [&](const std::string& name, const json& ev, double) {
        if (name == "samples")
            for (const auto& q : ev["seq"]) seqs.push_back(q.get<long>());
        return seqs.size() < 20;
    });
    writer.join();
    ::close(fd);
    for (int i : idle) ::close(i);
    w.finish({db::TrialStatus::complete, "", 20, 0});
    REQUIRE(seqs.size() == 20);
    for (std::size_t i = 0; i < seqs.size(); ++i) CHECK(seqs[i] == static_cast<long>(i));
    CHECK(proc->terminate() == 0);

    // A token file others may read is refused; without a file, one is made (0600) and reused.
    fs::permissions(token_file, fs::perms::group_read, fs::perm_options::add);
    auto bad = run(
        {bin(), "serve", "--listen", "127.0.0.2:0", "--db", db_path, "--token-file", token_file});
    CHECK(bad.exit_code == 2);
    CHECK_THAT(bad.err, Catch::Contains("chmod 600"));
    const auto cfg = dir + "/config";
    for (const char* said : {"made", "read"}) {
        test::Background s({"/usr/bin/env", "XDG_CONFIG_HOME=" + cfg, bin(), "serve", "--listen",
                            "127.0.0.2:0", "--db", db_path});
        s.next_line();
        auto second = s.next_line();
        INFO(second);
        CHECK_THAT(second, Catch::Contains(std::string("access token ") + said + " in " + cfg +
                                           "/siloflux/serve-token"));
        CHECK(s.terminate() == 0);
    }
    const auto st = fs::status(cfg + "/siloflux/serve-token");
    CHECK((st.permissions() & (fs::perms::group_all | fs::perms::others_all)) == fs::perms::none);
    fs::remove_all(dir);
}
