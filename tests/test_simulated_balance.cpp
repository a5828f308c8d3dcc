// The simulated balance's state machine: what it answers, what it streams, and its clock.
#include <catch2/catch.hpp>

#include "daq/ohaus_protocol.hpp"
#include "daq/simulated_balance.hpp"
#include "sim/analytic_discharge.hpp"

using namespace siloflux;
using daq::ohaus::LineKind;
using daq::ohaus::parse_line;

namespace {
std::string strip(std::string s) {
    while (!s.empty() && (s.back() == '\n' || s.back() == '\r')) s.pop_back();
    return s;
}
daq::SimulatedBalanceConfig quiet_config() {
    daq::SimulatedBalanceConfig c;
    c.noise_g = 0.0;
    c.phase = 0.0;  // slots at k / rate exactly: the times below are the slots'
    return c;
}
}  // namespace

TEST_CASE("simulated balance answers the set-up commands like an Explorer") {
    daq::SimulatedBalance b([](double) { return 0.0; }, quiet_config());
    auto pv = parse_line(strip(b.handle("PV", 0.0)));
    CHECK(pv.kind == LineKind::header);
    CHECK(pv.text.find("SIMULATED") != std::string::npos);
    CHECK(strip(b.handle("PSN", 0.0)) == "SIM-0000001");
    CHECK(b.handle("0M", 0.0) == "OK!\r\n");
    CHECK(b.handle("1U", 0.0) == "OK!\r\n");
    CHECK(strip(b.handle("PU", 0.0)) == "g");
    CHECK(b.handle("0U", 0.0) == "OK!\r\n");
    CHECK(strip(b.handle("PU", 0.0)) == "mg");
    CHECK(b.handle("XYZ", 0.0) == "ES\r\n");
    CHECK(b.handle("99U", 0.0) == "ES\r\n");
    CHECK(b.handle("15M", 0.0) == "ES\r\n");
    CHECK(b.handle("0P", 0.0) == "OK!\r\n");
}

TEST_CASE("OK! responses can be switched off, as with the balance's xRL setting") {
    auto cfg = quiet_config();
    cfg.ok_responses = false;
    daq::SimulatedBalance b([](double) { return 0.0; }, cfg);
    CHECK(b.handle("1U", 0.0).empty());
    CHECK(b.handle("T", 0.0).empty());
    CHECK(b.handle("bogus", 0.0) == "ES\r\n");
}

TEST_CASE("the clock starts at the first print command, CP streams at the display rate") {
    sim::AnalyticDischarge model;
    model.flux_g_s = 100.0;
    model.open_at_s = 1.0;
    model.onset_s = 0.0;
    daq::SimulatedBalance b([model](double t) { return model.mass_g(t); }, quiet_config());
    CHECK(b.tick(50.0).empty());  // not started yet: nothing printed
    CHECK(b.handle("CP", 100.0).empty());
    int lines = 0;
    double last = 0;
    for (int k = 0; k <= 40; ++k) {                             // 4 s of host time at 10 Hz
        auto out = b.tick(100.0 + 0.1 * k + (k ? 0.01 : 0.0));  // off the slot edges
        if (out.empty()) continue;
        ++lines;
        auto p = parse_line(strip(out));
        REQUIRE(p.kind == LineKind::weight);
        last = p.weight->value;
    }
    CHECK(lines == 41);
    // Asked at host time 4.01 s, the display shows its 4.00 s slot (it samples the pan on its
    // own schedule, not when the host happens to ask): 3.00 s of flow at 100 g/s. The margin
    // is one readability step, for the rounding to 0.01 g.
    CHECK(last == Approx(300.0).margin(0.011));
    b.handle("0P", 104.0);
    CHECK(b.tick(104.2).empty());
}

TEST_CASE("readings are flagged unstable while they move and stable at rest") {
    sim::AnalyticDischarge model;
    model.flux_g_s = 100.0;
    model.open_at_s = 2.0;
    model.onset_s = 0.0;
    model.fill_g = 50.0;  // drains after 0.5 s
    daq::SimulatedBalance b([model](double t) { return model.mass_g(t); }, quiet_config());
    b.handle("CP", 0.0);
    std::vector<bool> stable;
    for (int k = 0; k <= 60; ++k) {
        auto out = b.tick(0.1 * k + (k ? 0.01 : 0.0));
        if (!out.empty()) stable.push_back(parse_line(strip(out)).weight->stable);
    }
    REQUIRE(stable.size() == 61);
    CHECK(stable[15]);        // at rest before the opening
    CHECK_FALSE(stable[23]);  // while the mass rises
    CHECK(stable[60]);        // long after the fill has drained
}

TEST_CASE("tare zeroes the reading, the overload line appears above capacity") {
    auto cfg = quiet_config();
    cfg.capacity_g = 500.0;
    double pan = 250.0;
    daq::SimulatedBalance b([&pan](double) { return pan; }, cfg);
    auto before = parse_line(strip(b.handle("IP", 0.0)));
    CHECK(before.weight->value == Approx(250.0));
    CHECK(b.handle("T", 0.1) == "OK!\r\n");
    b.tick(0.2);
    auto after = parse_line(strip(b.handle("IP", 0.2)));
    CHECK(after.weight->value == Approx(0.0).margin(1e-9));
    pan = 600.0;
    b.tick(0.35);
    auto over = parse_line(strip(b.handle("IP", 0.35)));
    CHECK(over.kind == LineKind::overload);
    CHECK(b.handle("IP", 0.4) == "-OL-\r\n");
    // With the CR-only fault every line ends in CR alone, the overload line too.
    cfg.faults.cr_only = true;
    daq::SimulatedBalance cr([&pan](double) { return pan; }, cfg);
    CHECK(cr.handle("IP", 0.0) == "-OL-\r");
    pan = 100.0;
    cr.tick(0.1);
    const std::string reading = cr.handle("IP", 0.1);
    CHECK(reading.back() == '\r');
    CHECK(reading.find('\n') == std::string::npos);
}

TEST_CASE("bad simulated-balance and model settings are refused with the field named") {
    daq::SimulatedBalanceConfig c;
    c.rate_hz = 0;
    CHECK_THROWS_WITH(c.validate(), Catch::Contains("rate"));
    c = {};
    c.phase = 1.0;
    CHECK_THROWS_WITH(c.validate(), Catch::Contains("phase"));
    c = {};
    c.noise_g = -1;
    CHECK_THROWS_WITH(c.validate(), Catch::Contains("noise"));
    sim::AnalyticDischarge m;
    m.fill_g = 0;
    CHECK_THROWS_WITH(m.validate(), Catch::Contains("fill"));
    m = {};
    m.flux_g_s = -5;
    CHECK_THROWS_WITH(m.validate(), Catch::Contains("flux"));
}

TEST_CASE("the analytic discharge: onset ramp, constant flux, end when drained") {
    sim::AnalyticDischarge m{200.0, 2.0, 0.4, 1000.0, 50.0};
    CHECK(m.mass_g(1.0) == 50.0);
    CHECK(m.mass_g(2.2) == Approx(50.0 + 200.0 * 0.2 * 0.2 / 0.8));
    // After the onset the slope is exactly Q.
    CHECK(m.mass_g(4.0) - m.mass_g(3.0) == Approx(200.0));
    CHECK(m.mass_g(m.end_s() + 1.0) == Approx(1050.0));
    CHECK(m.mass_g(m.end_s() - 0.01) == Approx(1050.0 - 2.0));
}

TEST_CASE("by default the display's slots fall half a period after the host's clock start") {
    // A poll sent on the host's schedule then never races a slot (see SimulatedBalanceConfig).
    daq::SimulatedBalanceConfig c;
    c.noise_g = 0.0;
    double t_seen = -1;
    daq::SimulatedBalance b(
        [&t_seen](double t) {
            t_seen = t;
            return 1000.0 * t;
        },
        c);
    b.handle("CP", 10.0);
    CHECK(b.tick(10.04).empty());
    auto line = b.tick(10.051);
    REQUIRE_FALSE(line.empty());
    CHECK(t_seen == Approx(0.05).margin(1e-12));  // the pan read at its slot, not at 10.051
    REQUIRE(b.next_due_s());
    CHECK(*b.next_due_s() == Approx(10.15).margin(1e-12));
}
