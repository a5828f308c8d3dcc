// The OHAUS protocol layer: framing, line classification, commands, the balance-side format.
#include <catch2/catch.hpp>

#include <algorithm>
#include <random>

#include "daq/ohaus_protocol.hpp"
#include "tests/line_oracle.hpp"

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

TEST_CASE("overload and underload lines are told as such, never weights, never junk") {
    for (std::string s : {"-OL-", "OL", "o-l", "  Overload ", "*OL*", "- O L -"}) {
        INFO(s);
        CHECK(parse_line(s).kind == LineKind::overload);
    }
    for (std::string s : {"-UL-", "UL", "Underload", "u-l"}) {
        INFO(s);
        CHECK(parse_line(s).kind == LineKind::underload);
    }
    // Near misses: a digit, another word, or a byte of noise inside make it no overload (noise
    // before or after a line is dropped, as for a weight).
    for (std::string s :
         {"OL 1", "-0L-", "OLD", "COOL", "-O\xffL-", "12.3 g OL", "OVER", "------"}) {
        INFO(s);
        CHECK(parse_line(s).kind != LineKind::overload);
        CHECK(parse_line(s).kind != LineKind::underload);
    }
    CHECK(std::string(to_string(LineKind::overload)) == "overload");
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
    }
}

TEST_CASE("framing: CR LF, CR-only and LF-only endings, partial lines, over-long runs") {
    LineFramer f;
    f.push("     192.21 g\r\n");
    auto a = f.next();
    REQUIRE(a.status == FrameStatus::line);
    CHECK(a.line == "     192.21 g");
    auto lf = f.next();  // the LF of the CR LF pair: an empty line
    REQUIRE(lf.status == FrameStatus::line);
    CHECK(parse_line(lf.line).kind == LineKind::empty);
    CHECK(f.next().status == FrameStatus::need_more);
    f.push("  12.3 g\r  13.4 g\n  12.");
    CHECK(f.next().line == "  12.3 g");
    CHECK(f.next().line == "  13.4 g");
    CHECK(f.next().status == FrameStatus::need_more);
    f.push("5 g\r");
    CHECK(f.next().line == "  12.5 g");  // a line split across pushes comes out whole
    // A terminated run longer than the longest line: one invalid frame, then framing goes on.
    f.push(std::string(300, 'x') + "\r  14.0 g\r");
    CHECK(f.next().status == FrameStatus::invalid);
    CHECK(f.next().line == "  14.0 g");
    CHECK(f.overflows() == 1);
    // Exactly the longest line is a line; one byte more is not.
    f.push(std::string(max_line_bytes, ' ') + "\r" + std::string(max_line_bytes + 1, ' ') + "\r");
    CHECK(f.next().status == FrameStatus::line);
    CHECK(f.next().status == FrameStatus::invalid);
    CHECK(f.overflows() == 2);
}

TEST_CASE(
    "an overflow discards everything up to the next line end: a line begun in noise never comes "
    "out") {
    // 300 bytes of noise without a line end, then "    312.45 g" split at every byte: the old
    // framer dropped the noise and framed the line's tail ("2.45 g", "45 g") as a reading.
    const std::string line = "    312.45 g";
    for (std::size_t noise : {129u, 200u, 300u, 1000u})
        for (std::size_t cut = 0; cut <= line.size(); ++cut) {
            INFO("noise " << noise << " bytes, line split after " << cut << " bytes");
            LineFramer f;
            f.push(std::string(noise, '#'));
            CHECK(f.next().status == FrameStatus::invalid);
            CHECK(f.discarding());
            f.push(line.substr(0, cut));
            CHECK(f.next().status == FrameStatus::need_more);
            f.push(line.substr(cut) + "\r\n     312.55 g\r\n");
            auto n = f.next();  // the LF after the discarded CR: empty
            REQUIRE(n.status == FrameStatus::line);
            CHECK(n.line.empty());
            CHECK_FALSE(f.discarding());
            CHECK(f.next().line == "     312.55 g");  // the next clean line is kept
            CHECK(f.overflows() == 1);                // the noise and its tail: one bad line
        }
    // Noise shorter than the cap joins the line: one line, never a weight.
    LineFramer f;
    f.push(std::string(100, '#') + "    31");
    CHECK(f.next().status == FrameStatus::need_more);
    f.push("2.45 g\r");
    auto j = f.next();
    REQUIRE(j.status == FrameStatus::line);
    CHECK(parse_line(j.line).kind == LineKind::unknown);
}

TEST_CASE("framing does not depend on how the bytes are split into reads") {
    // Random streams of lines, noise runs around the cap and line ends, fed in random chunks:
    // always what the whole input cut at its line ends gives (tests/line_oracle.hpp).
    std::mt19937 rng(7);
    const std::string alphabet = "0123456789. g#\x01\xff";
    for (int round = 0; round < 3000; ++round) {
        std::string s;
        int parts = 1 + static_cast<int>(rng() % 8);
        for (int p = 0; p < parts; ++p) {
            std::size_t len = rng() % 3 == 0 ? 100 + rng() % 60 : rng() % 20;
            for (std::size_t k = 0; k < len; ++k) s += alphabet[rng() % alphabet.size()];
            s += "\r\n"[rng() % 2];
        }
        if (rng() % 2) s.resize(rng() % (s.size() + 1));
        std::vector<std::size_t> cuts;
        for (std::size_t k = rng() % 6; k > 0; --k) cuts.push_back(rng() % (s.size() + 1));
        std::sort(cuts.begin(), cuts.end());
        INFO("round " << round);
        CHECK(siloflux::test::frame_in_chunks(s, cuts) == siloflux::test::frame_whole(s));
    }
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
