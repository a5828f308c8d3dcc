// Serial settings found, not guessed: the UART model of a mismatched line, and the probe that
// finds a balance's baud and data format, in memory at every format and on a pty at every baud.
#include <catch2/catch.hpp>

#include <fmt/format.h>
#include <bit>
#include <thread>

#include "daq/line_probe.hpp"
#include "daq/memory_stream.hpp"
#include "daq/pty.hpp"
#include "daq/serial_port.hpp"
#include "daq/simulated_balance.hpp"
#include "daq/uart.hpp"
#include "sim/analytic_discharge.hpp"

using namespace siloflux;
using namespace std::chrono_literals;

namespace {

std::vector<daq::LineFormat> all_settings() { return daq::likely_formats(); }

bool same_frame(const daq::LineFormat& a, const daq::LineFormat& b) {
    // A receiver checks one stop bit: 7N2 sent is read as such by 7N1 (not an Explorer format).
    return a.baud == b.baud && a.data_bits == b.data_bits && a.parity == b.parity;
}

std::string ascii_table() {
    std::string s;
    for (int c = 0; c < 128; ++c) s.push_back(static_cast<char>(c));
    return s;
}

bool odd_ones(unsigned v) { return (std::popcount(v) & 1U) != 0; }

// What the simulated balance prints: its PV answer, an OK!, weights, ES.
const std::string balance_speech =
    "EX602 SIMULATED siloflux 0.1.0\r\nOK!\r\n      12.34 g\r\n     -0.01 g ?\r\nES\r\n"
    "    6200.00 g\r\n";

daq::SimulatedBalanceConfig at(const daq::LineFormat& f) {
    daq::SimulatedBalanceConfig c;
    c.line = f;
    c.serial = "8033123456";
    return c;
}

}  // namespace

TEST_CASE("UART model: a matched line delivers every byte, a 7-bit one each byte's low 7 bits") {
    const auto all = ascii_table();
    for (const auto& f : all_settings()) {
        INFO(f.to_string());
        CHECK(daq::uart_transfer(all, f, f) == all);
    }
    std::string high(1, static_cast<char>(0xC1));
    CHECK(daq::uart_transfer(high, {9600, 7, daq::Parity::even, 1},
                             {9600, 7, daq::Parity::even, 1}) == std::string(1, '\x41'));
}

TEST_CASE("UART model: formats that disagree give the bytes a real receiver gives, bit for bit") {
    // Closed forms from the frame's bits (start, data low bit first, parity, stop), back to back
    // at the same baud, byte by byte over all 128 ASCII codes.
    const auto all = ascii_table();
    const daq::LineFormat n81{9600, 8, daq::Parity::none, 1}, e71{9600, 7, daq::Parity::even, 1},
        e81{9600, 8, daq::Parity::even, 1}, n72{9600, 7, daq::Parity::none, 2};

    // 8N1 reading 7E1: the parity bit is read as the eighth data bit.
    std::string want;
    for (unsigned c = 0; c < 128; ++c)
        want.push_back(static_cast<char>(c | (odd_ones(c) ? 0x80U : 0U)));
    CHECK(daq::uart_transfer(all, e71, n81) == want);

    // 7E1 reading 8N1: the eighth data bit (0 in ASCII) is read as parity: a code with an odd
    // count of ones fails it and arrives as NUL (INPCK).
    want.clear();
    for (unsigned c = 0; c < 128; ++c) want.push_back(odd_ones(c) ? '\0' : static_cast<char>(c));
    CHECK(daq::uart_transfer(all, n81, e71) == want);

    // 8N1 reading 8E1: the parity bit is read as the stop bit; where it is 0 (an even count) the
    // frame is broken and the byte dropped (IGNPAR).
    want.clear();
    for (unsigned c = 0; c < 128; ++c)
        if (odd_ones(c)) want.push_back(static_cast<char>(c));
    CHECK(daq::uart_transfer(all, e81, n81) == want);

    // 7N2 reading 8N1: the eighth data bit, 0 in ASCII, falls where the stop bit must be: every
    // byte is a framing error, dropped.
    CHECK(daq::uart_transfer(all, n81, n72).empty());

    // A receiver at half the rate: every bit it samples is one the sender sent, so bytes arrive,
    // but not the ones sent.
    const auto half = daq::uart_transfer("PV\r\n", {19200, 8, daq::Parity::none, 1}, n81);
    CHECK_FALSE(half.empty());
    CHECK(half != "PV\r\n");
}

TEST_CASE("UART model: of 36 x 36 settings only the balance's own gives a valid line") {
    std::size_t with_bytes = 0, mismatches = 0;
    for (const auto& tx : all_settings())
        for (const auto& rx : all_settings()) {
            INFO("balance " << tx.to_string() << ", host " << rx.to_string());
            const auto got = daq::uart_transfer(balance_speech, tx, rx);
            CHECK(daq::is_valid_answer(got) == same_frame(tx, rx));
            if (!same_frame(tx, rx)) {
                ++mismatches;
                with_bytes += !got.empty();
            }
        }
    // A wrong setting is not a silent one, mostly: bytes arrive at most of them.
    CHECK(mismatches == 36 * 35);
    CHECK(with_bytes > mismatches / 2);
}

TEST_CASE("the probe finds the balance at each of the 36 settings, in memory") {
    sim::AnalyticDischarge model{100.0, 1.0, 0.2, 3000.0, 0.0};
    double slowest = 0, first = 99;
    for (const auto& f : all_settings()) {
        INFO(f.to_string());
        daq::SimulatedBalance balance([&](double t) { return model.mass_g(t); }, at(f));
        daq::MemoryBalanceStream stream(balance);
        const auto r = daq::probe_line([&](const daq::LineFormat& g) { return stream.open_at(g); });
        REQUIRE(r.found);
        CHECK(*r.found == f);
        CHECK(r.info.serial == "8033123456");
        CHECK(r.info.version.find("EX602") != std::string::npos);
        CHECK(r.summary().find("serial 8033123456, at " + f.to_string()) != std::string::npos);
        slowest = std::max(slowest, r.seconds);
        if (f == all_settings().front()) first = r.seconds;
        // Every setting before it was heard and refused: it is found on its turn.
        const auto order = all_settings();
        const auto turn = std::find(order.begin(), order.end(), f) - order.begin();
        CHECK(r.tries.size() == static_cast<std::size_t>(turn) + 1);
    }
    // The whole search, on the balance's clock, for the last setting tried (1200 7N2): 35
    // silent or garbled tries, each 120 ms of listening plus a few characters' time on the wire
    // (67 ms at 1200 baud), then the PV/PSN exchange (0.3 s of draining, then the answers):
    // about 5.5 s. The bound of 8 s keeps the probe to seconds; the factory setting (9600 8N1,
    // the first tried) is found in well under one.
    CHECK(slowest < 8.0);
    CHECK(first < 1.0);
}

TEST_CASE("a wrong setting is named, with the one the balance answers at") {
    sim::AnalyticDischarge model{100.0, 1.0, 0.2, 3000.0, 0.0};
    const daq::LineFormat balance_at{19200, 7, daq::Parity::even, 1};
    daq::SimulatedBalance balance([&](double t) { return model.mass_g(t); }, at(balance_at));
    daq::MemoryBalanceStream stream(balance);
    const daq::LineFormat host{9600, 8, daq::Parity::none, 1};
    stream.set_host_format(host);

    // The driver at the wrong setting: a set-up error of the kind that asks for a probe.
    daq::BalanceSettings bs;
    bs.setup_timeout = 500ms;
    daq::OhausBalance driver(stream, bs);
    CHECK_THROWS_AS(driver.set_up(), daq::NoValidAnswer);

    const auto probe = daq::probe_line([&](const daq::LineFormat& g) { return stream.open_at(g); });
    REQUIRE(probe.found);
    const auto msg =
        daq::wrong_setting_message("(the driver's message)", "/dev/ttyUSB0", host, true, probe);
    CHECK(msg ==
          "bytes arrive on /dev/ttyUSB0 but no valid line at 9600 8N1; the balance answers at "
          "19200 7E1: use --baud 19200 --parity even --data-bits 7 (or --baud auto)");
    CHECK(daq::LineFormat{9600, 7, daq::Parity::none, 2}.flags() == "--data-bits 7 --stop-bits 2");
    CHECK(daq::LineFormat{}.flags().empty());

    // Found at that setting, the driver sets up as on a matched line.
    stream.set_host_format(*probe.found);
    daq::OhausBalance again(stream, bs);
    CHECK(again.set_up().serial == "8033123456");
}

TEST_CASE("a silent line: every setting tried, and the message says nothing arrived") {
    sim::AnalyticDischarge model{100.0, 1.0, 0.2, 3000.0, 0.0};
    auto cfg = at({});
    cfg.faults.mute = true;
    daq::SimulatedBalance balance([&](double t) { return model.mass_g(t); }, cfg);
    daq::MemoryBalanceStream stream(balance);
    const auto r = daq::probe_line([&](const daq::LineFormat& g) { return stream.open_at(g); });
    CHECK_FALSE(r.found);
    CHECK(r.tries.size() == 36);
    CHECK_FALSE(r.bytes_arrived());
    CHECK(r.summary().find("no balance answered at any of 36 settings") == 0);
    CHECK(r.summary().find("nothing arrived") != std::string::npos);
    CHECK(daq::wrong_setting_message("no OHAUS balance answered", "/dev/ttyUSB0", {}, false, r)
              .find("no OHAUS balance answered; no setting of the Explorer's menu got a valid "
                    "line either (36 tried in ") == 0);
}

TEST_CASE("the simulated balance refuses a setting its menu does not have") {
    auto c = at({});
    c.line.baud = 57600;
    CHECK_THROWS_WITH(c.validate(), Catch::Contains("not 57600"));
    c.line = {9600, 7, daq::Parity::none, 1};
    CHECK_THROWS_WITH(c.validate(), Catch::Contains("not 7N1"));
}

TEST_CASE("on a pty the simulated balance answers only at its own baud, and the probe finds it") {
    // A pty keeps 8N1 whatever the host sets, so only the rate is modelled here (the formats
    // are tested in memory above). The candidates are the six rates at 8N1: on a pty every
    // format of the right rate would be heard.
    std::vector<daq::LineFormat> rates;
    for (unsigned b : {9600U, 2400U, 19200U, 4800U, 38400U, 1200U})
        rates.push_back({b, 8, daq::Parity::none, 1});
    sim::AnalyticDischarge model{100.0, 1.0, 0.2, 3000.0, 0.0};
    for (const auto& f : rates) {
        INFO(f.to_string());
        daq::SimulatedBalance balance([&](double t) { return model.mass_g(t); }, at(f));
        daq::PseudoTerminal pty;
        std::atomic<bool> stop{false};
        std::thread server([&] { daq::serve_pty(pty.master_fd(), balance, stop); });
        daq::SerialSettings s;
        s.port = pty.slave_path();
        daq::ProbeOptions po;
        po.candidates = rates;
        const auto r = daq::probe_serial_port(s, po);
        stop.store(true);
        server.join();
        REQUIRE(r.found);
        CHECK(r.found->baud == f.baud);
        CHECK(r.info.serial == "8033123456");
    }
}
