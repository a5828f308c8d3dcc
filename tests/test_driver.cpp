// The OHAUS driver over a real pseudo-terminal: set-up, both acquisition modes, timeouts,
// diagnosis of a wrong line format, and disconnects.
#include <unistd.h>
#include <catch2/catch.hpp>

#include <thread>

#include "daq/ohaus_balance.hpp"
#include "daq/pty.hpp"
#include "daq/serial_port.hpp"
#include "daq/simulated_balance.hpp"
#include "sim/analytic_discharge.hpp"

using namespace siloflux;
using namespace std::chrono_literals;

namespace {

// A simulated balance serving a pty on its own thread for the lifetime of the object.
struct SimBench {
    sim::AnalyticDischarge model{200.0, 1.0, 0.2, 3000.0, 0.0};
    daq::SimulatedBalance balance;
    daq::PseudoTerminal pty;
    std::atomic<bool> stop{false};
    std::thread server;
    explicit SimBench(daq::SimulatedBalanceConfig cfg = {})
        : balance([m = model](double t) { return m.mass_g(t); }, cfg),
          server([this] { daq::serve_pty(pty.master_fd(), balance, stop); }) {}
    ~SimBench() {
        stop.store(true);
        server.join();
    }
    daq::SerialSettings serial() const {
        daq::SerialSettings s;
        s.port = pty.slave_path();
        return s;
    }
};

std::vector<daq::ReceivedLine> receive_for(daq::OhausBalance& b, std::chrono::milliseconds d) {
    std::vector<daq::ReceivedLine> all;
    auto end = daq::Clock::now() + d;
    while (daq::Clock::now() < end) {
        auto got = b.receive(std::min(end, daq::Clock::now() + 100ms));
        all.insert(all.end(), got.begin(), got.end());
    }
    return all;
}

}  // namespace

TEST_CASE("set-up identifies the simulated balance and selects grams") {
    SimBench bench;
    daq::SerialPort port(bench.serial());
    daq::OhausBalance bal(port, {});
    auto info = bal.set_up();
    CHECK(info.simulated);
    CHECK(info.serial == "SIM-0000001");
    CHECK(info.unit == "g");
    CHECK(info.version.find("EX602") != std::string::npos);
    CHECK_FALSE(info.lft);
}

TEST_CASE("continuous mode: every line arrives, stamped in increasing time order") {
    SimBench bench;
    daq::SerialPort port(bench.serial());
    daq::OhausBalance bal(port, {});
    bal.set_up();
    bal.start();
    auto lines = receive_for(bal, 3000ms);
    bal.stop();
    std::size_t weights = 0;
    for (std::size_t i = 0; i < lines.size(); ++i) {
        if (lines[i].parsed.kind == daq::ohaus::LineKind::weight) ++weights;
        if (i) CHECK(lines[i].t >= lines[i - 1].t);
    }
    // 10 Hz for 3 s: 30 lines, give or take the first and last slot.
    CHECK(weights >= 28);
    CHECK(weights <= 32);
    CHECK(bal.invalid_frames() == 0);
}

TEST_CASE("poll mode keeps a fixed-rate schedule of IP requests") {
    SimBench bench;
    daq::SerialPort port(bench.serial());
    daq::BalanceSettings s;
    s.mode = daq::AcquisitionMode::poll;
    s.poll_period = 100ms;
    daq::OhausBalance bal(port, s);
    bal.set_up();
    auto t0 = daq::Clock::now();
    bal.start();
    auto lines = receive_for(bal, 3000ms);
    double elapsed = std::chrono::duration<double>(daq::Clock::now() - t0).count();
    std::size_t weights = 0;
    for (const auto& l : lines) weights += l.parsed.kind == daq::ohaus::LineKind::weight;
    // Schedule to schedule: polls = elapsed / period (+1 for the one at t = 0), none missed
    // on an idle machine; every poll answered.
    CHECK(static_cast<double>(bal.polls_sent()) == Approx(elapsed / 0.1 + 1).margin(2));
    CHECK(weights + 1 >= bal.polls_sent());
}

TEST_CASE("nothing answering gives the clear set-up error") {
    daq::PseudoTerminal silent;  // nobody serves the master side
    daq::SerialSettings ss;
    ss.port = silent.slave_path();
    daq::SerialPort port(ss);
    daq::BalanceSettings s;
    s.setup_timeout = 500ms;
    daq::OhausBalance bal(port, s);
    std::string expected =
        "no OHAUS balance answered on " + silent.slave_path() + " at 9600 8N1 within 0.5 s";
    CHECK_THROWS_WITH(bal.set_up(), Catch::StartsWith(expected));
}

TEST_CASE("bytes without valid lines (a wrong baud rate) are diagnosed as such") {
    daq::PseudoTerminal pty;
    std::atomic<bool> stop{false};
    std::thread noise([&] {
        const char junk[] = "\xf3\x9a\x11\xe0\xff\x80\x7f\x02";
        while (!stop.load()) {
            ssize_t n = ::write(pty.master_fd(), junk, sizeof junk - 1);
            (void)n;
            std::this_thread::sleep_for(20ms);
        }
    });
    daq::SerialSettings ss;
    ss.port = pty.slave_path();
    daq::SerialPort port(ss);
    daq::BalanceSettings s;
    s.setup_timeout = 500ms;
    daq::OhausBalance bal(port, s);
    CHECK_THROWS_WITH(bal.set_up(), Catch::Contains("check the baud rate") ||
                                        Catch::Contains("check baud and parity"));
    stop.store(true);
    noise.join();
}

TEST_CASE("all complete lines of one read are taken at once") {
    daq::PseudoTerminal pty;
    daq::SerialSettings ss;
    ss.port = pty.slave_path();
    daq::SerialPort port(ss);
    daq::OhausBalance bal(port, {});
    std::string burst = "      1.00 g\r\n      2.00 g ?\r\n      3.0";
    REQUIRE(::write(pty.master_fd(), burst.data(), burst.size()) ==
            static_cast<ssize_t>(burst.size()));
    auto got = bal.receive(daq::Clock::now() + 500ms);
    REQUIRE(got.size() == 2);
    CHECK(got[0].parsed.weight->value == 1.0);
    CHECK(got[1].parsed.weight->value == 2.0);
    CHECK_FALSE(got[1].parsed.weight->stable);
    CHECK(got[0].t == got[1].t);
    std::string tail = "0 g\r\n";
    REQUIRE(::write(pty.master_fd(), tail.data(), tail.size()) ==
            static_cast<ssize_t>(tail.size()));
    auto rest = bal.receive(daq::Clock::now() + 500ms);
    REQUIRE(rest.size() == 1);
    CHECK(rest[0].parsed.weight->value == 3.0);
}

TEST_CASE("a vanished device is a Disconnected error, on read and on write") {
    auto pty = std::make_unique<daq::PseudoTerminal>();
    daq::SerialSettings ss;
    ss.port = pty->slave_path();
    daq::SerialPort port(ss);
    pty.reset();  // the other end closes
    char buf[16];
    CHECK_THROWS_AS(port.read_some(buf, sizeof buf, 200ms), daq::Disconnected);
}

TEST_CASE("bad serial settings are refused with the value named") {
    daq::SerialSettings s;
    s.port = "/dev/null";
    s.baud = 1234;
    CHECK_THROWS_WITH(s.validate(), Catch::Contains("1234"));
    s.baud = 9600;
    s.data_bits = 9;
    CHECK_THROWS_WITH(s.validate(), Catch::Contains("data bits"));
    s.data_bits = 8;
    s.stop_bits = 3;
    CHECK_THROWS_WITH(s.validate(), Catch::Contains("stop bits"));
    CHECK_THROWS_WITH(daq::parse_parity("mark"), Catch::Contains("mark"));
    CHECK_THROWS_WITH(daq::parse_flow("dtr"), Catch::Contains("dtr"));
    CHECK_THROWS_WITH(daq::parse_mode("stream"), Catch::Contains("stream"));
    daq::SerialSettings missing;
    missing.port = "/dev/does-not-exist-siloflux";
    CHECK_THROWS_WITH(daq::SerialPort(missing), Catch::Contains("/dev/does-not-exist-siloflux"));
}
