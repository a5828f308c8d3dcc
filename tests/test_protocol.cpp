// The OHAUS protocol layer: framing, line classification, commands, the balance-side format.
#include <catch2/catch.hpp>

#include <random>

#include "daq/ohaus_protocol.hpp"

using namespace siloflux::daq::ohaus;

TEST_CASE("the manual's example lines parse by tokens") {
    struct Case {
        const char* line;
        double value;
        const char* unit;
        bool stable;
        const char* legend;
    };
    // EX instruction manual, output format examples (with the manual's 11-character field).
    const Case cases[] = {
        {"     192.21 g", 192.21, "g", true, ""},
        {"       0.01 g ?", 0.01, "g", false, ""},
        {"       0.01 g    00:00:00", 0.01, "g", true, "00:00:00"},
        {"     176.30 g ? 00:00:15", 176.30, "g", false, "00:00:15"},
        {"     192.08 g   00:00:30", 192.08, "g", true, "00:00:30"},
        {"     207.80 g TOTAL", 207.80, "g", true, "TOTAL"},
        // The field table's widths (10-character weight, 5-character unit), trailing blanks.
        {"    192.21 g       ", 192.21, "g", true, ""},
        // Sign attached (Adventurer style) and separated by spaces (Defender style).
        {"    -12.34 g", -12.34, "g", true, ""},
        {"-      1.640 kg    N", -1.640, "kg", true, "N"},
        {"   0.360 kg ?G", 0.360, "kg", false, "G"},
        {"   1234.[5]     g", 1234.5, "g", true, ""},
        {"  1500 mg", 1500.0, "mg", true, ""},
        {"   12.34 g NET", 12.34, "g", true, "NET"},
    };
    for (const auto& c : cases) {
        INFO(c.line);
        auto p = parse_line(c.line);
        REQUIRE(p.kind == LineKind::weight);
        REQUIRE(p.weight);
        CHECK(p.weight->value == Approx(c.value).margin(1e-12));
        CHECK(p.weight->unit == c.unit);
        CHECK(p.weight->stable == c.stable);
        CHECK(p.weight->legend == c.legend);
    }
}

TEST_CASE("acknowledgements, errors and print-content headers are classified, never weights") {
    CHECK(parse_line("OK!").kind == LineKind::ok);
    CHECK(parse_line("ES").kind == LineKind::error);
    CHECK(parse_line("  ES  ").kind == LineKind::error);
    for (const char* h : {"Net: 302.4 g ? N", "Tare: 7.9 g T", "11/17/2017 15:04:21",
                          "Balance ID: EX602", "EX602 SIMULATED siloflux 0.1.0", "Weighing"}) {
        INFO(h);
        auto p = parse_line(h);
        CHECK(p.kind == LineKind::header);
        CHECK_FALSE(p.weight);
    }
    CHECK(parse_line("").kind == LineKind::empty);
    CHECK(parse_line(std::string("\0\0\0", 3)).kind == LineKind::empty);
}

TEST_CASE("hostile lines are unknown, not weights") {
    for (std::string s :
         {"12.34", "12.34 g extra", "1.2.3 g", "--12 g", "12.34 g ? ?", "-OL-", "Err 4", "#$%^&*",
          "12..3 g", "[1] g", "12.34 gramsgrams", "9999999999999999999 g", "- ", "-"}) {
        INFO(s);
        auto p = parse_line(s);
        CHECK(p.kind != LineKind::weight);
        CHECK_FALSE(p.weight);
    }
    // A byte of line noise inside a reading may have replaced a digit: never a weight.
    auto p =
        parse_line(std::string("   12\xff"
                               "3.45 g"));
    CHECK(p.kind == LineKind::unknown);
    // Noise before or after the line (NUL padding, a Latin-1 byte after a reset) is dropped.
    auto q = parse_line(std::string("\0\xe9   12.34 g\0", 13));
    REQUIRE(q.kind == LineKind::weight);
    CHECK(q.weight->value == Approx(12.34));
}

TEST_CASE("random bytes never crash the parser and never make a negative zero") {
    std::mt19937 rng(42);
    std::uniform_int_distribution<int> byte(0, 255), len(0, 64);
    for (int i = 0; i < 20000; ++i) {
        std::string s(static_cast<std::size_t>(len(rng)), '\0');
        for (auto& c : s) c = static_cast<char>(byte(rng));
        auto p = parse_line(s);
        if (p.weight) CHECK_FALSE((std::signbit(p.weight->value) && p.weight->value == 0.0));
        auto f = next_frame(s);
        CHECK(f.consumed <= s.size());
    }
}

TEST_CASE("framing: CR LF, CR-only and LF-only endings, over-long junk, partial lines") {
    auto f = next_frame("     192.21 g\r\n");
    REQUIRE(f.status == FrameStatus::line);
    CHECK(f.line == "     192.21 g");
    CHECK(f.consumed == 14);  // the LF is left: it frames as an empty line next
    auto rest = next_frame("\n");
    CHECK(rest.status == FrameStatus::line);
    CHECK(parse_line(rest.line).kind == LineKind::empty);
    CHECK(next_frame("  12.3 g\r  13.4 g\r").line == "  12.3 g");
    CHECK(next_frame("  12.3 g\n").line == "  12.3 g");
    CHECK(next_frame("  12.3").status == FrameStatus::need_more);
    std::string junk(300, 'x');
    auto j = next_frame(junk);
    CHECK(j.status == FrameStatus::invalid);
    CHECK(j.consumed == 300);
    auto j2 = next_frame(junk + "\r\n");
    CHECK(j2.status == FrameStatus::invalid);
}

TEST_CASE("commands use the Explorer numbering and CR LF") {
    CHECK(cmd_immediate_print() == "IP\r\n");
    CHECK(cmd_print() == "P\r\n");
    CHECK(cmd_stable_print() == "SP\r\n");
    CHECK(cmd_continuous_print() == "CP\r\n");
    CHECK(cmd_interval_print(15) == "15P\r\n");
    CHECK(cmd_stop_print() == "0P\r\n");
    CHECK(cmd_zero() == "Z\r\n");
    CHECK(cmd_tare() == "T\r\n");
    CHECK(cmd_print_unit() == "PU\r\n");
    CHECK(cmd_set_unit(Unit::g) == "1U\r\n");  // Explorer: 1 = g (Scout: 1 = g too, 2 = kg)
    CHECK(cmd_set_unit(Unit::mg) == "0U\r\n");
    CHECK(cmd_set_mode(Mode::weighing) == "0M\r\n");  // Explorer: 0 = weighing (Scout: 1M)
    CHECK(cmd_print_version() == "PV\r\n");
    CHECK(cmd_print_serial() == "PSN\r\n");
    CHECK(cmd_on() == "ON\r\n");
    CHECK_THROWS_AS(cmd_interval_print(0), std::invalid_argument);
    CHECK_THROWS_AS(cmd_interval_print(3601), std::invalid_argument);
    CHECK_THROWS_AS(cmd_set_unit(21), std::invalid_argument);
    CHECK_THROWS_AS(cmd_set_mode(-1), std::invalid_argument);
}

TEST_CASE("the balance-side format round-trips through the parser") {
    CHECK(format_weight_line(192.21, "g", true, 2) == "     192.21 g");
    CHECK(format_weight_line(0.01, "g", false, 2) == "       0.01 g ?");
    CHECK(format_weight_line(176.3, "g", false, 2, "00:00:15") == "     176.30 g ? 00:00:15");
    CHECK(format_weight_line(-12.34, "g", true, 2) == "     -12.34 g");
    CHECK(format_weight_line(-0.001, "g", true, 2) == "       0.00 g");  // no "-0.00"
    for (auto style : {LineStyle::manual, LineStyle::spec}) {
        for (double v : {0.0, 0.01, -3.5, 612.34, 6199.99}) {
            for (bool stable : {true, false}) {
                auto p = parse_line(format_weight_line(v, "g", stable, 2, {}, style));
                REQUIRE(p.kind == LineKind::weight);
                CHECK(p.weight->value == Approx(v).margin(0.005));
                CHECK(p.weight->stable == stable);
            }
        }
    }
}

TEST_CASE("raw bytes are escaped losslessly") {
    std::string raw("ab\\c\r\n\0\xff", 8);
    auto e = escape_raw(raw);
    CHECK(e == "ab\\\\c\\x0D\\x0A\\x00\\xFF");
    CHECK(unescape_raw(e) == raw);
    CHECK_FALSE(unescape_raw("bad\\q"));
    CHECK_FALSE(unescape_raw("\\x4"));
}

TEST_CASE("unit conversion covers the mass units and refuses the others") {
    CHECK(grams_per_unit("g") == 1.0);
    CHECK(grams_per_unit("mg") == 1e-3);
    CHECK(grams_per_unit("kg") == 1e3);
    CHECK(*grams_per_unit("lb") == Approx(453.59237));
    CHECK_FALSE(grams_per_unit("N"));
    CHECK_FALSE(grams_per_unit("PCS"));
}
