// OHAUS interface protocol, as the Explorer EX series speaks it (see docs/acquisition.md and
// the OHAUS Explorer instruction manual, "Interface Commands" table and "Output format").
//
// This is a pure layer: bytes in, classified lines and command strings out. No I/O, no clock.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace siloflux::daq::ohaus {

// ---- framing ---------------------------------------------------------------------------------

// What the framer has next.
enum class FrameStatus {
    need_more,  // no complete line: wait for more bytes
    line,       // a complete line, its terminator removed
    invalid,    // an overflow: a run of more than the longest line without a terminator, and
                // everything up to the next terminator after it, discarded as one bad line
};

struct Frame {
    FrameStatus status = FrameStatus::need_more;
    // The line without its terminator (status == line). It points into the framer's buffer and
    // is valid until the framer's next push(), next() or reset().
    std::string_view line;
};

// Longest line the balance can send: 10+1+5+1+1+1+10 characters plus CR LF per the manual;
// anything far longer without a terminator is junk (a wrong baud rate, line noise).
inline constexpr std::size_t max_line_bytes = 128;

// Splits a byte stream, fed in chunks of any size, into lines. A line ends at CR or LF, so CR
// LF, CR-only and LF-only endings all work; the LF of a CR LF pair shows up as an empty line,
// which callers skip.
//
// Overflow: when more than `max_line` bytes arrive without a terminator, the framer reports one
// invalid frame and then discards every byte up to and including the next CR or LF. A line
// that began inside the noise is never returned, however the bytes were split across reads:
// without that state, the tail of a real line after the cut (`2.45 g` of `    312.45 g`) would
// frame as a valid weight the balance never printed. Every user of the line layer (the driver,
// the simulated balance's command reader, capture import) goes through this one framer.
class LineFramer {
  public:
    explicit LineFramer(std::size_t max_line = max_line_bytes) : max_line_(max_line) {}
    // Appends bytes. Invalidates the line of the last frame returned.
    void push(std::string_view bytes);
    // The next frame of what has been pushed: a line, an overflow, or need_more.
    Frame next();
    // Forgets everything buffered, and any overflow being discarded.
    void reset();
    // Overflows reported so far (each one bad line).
    std::uint64_t overflows() const { return overflows_; }
    // Whether the framer is discarding the rest of an overflow (waiting for its terminator).
    bool discarding() const { return discarding_; }

  private:
    std::size_t max_line_;
    std::string buf_;
    std::size_t pos_ = 0;  // start of the unread bytes in buf_
    bool discarding_ = false;
    std::uint64_t overflows_ = 0;
};

// ---- lines -----------------------------------------------------------------------------------

enum class LineKind {
    empty,      // nothing printable (e.g. the LF after a CR, or NUL padding)
    weight,     // a weight reading
    ok,         // "OK!": command acknowledged
    error,      // "ES": invalid command, or a stable-print request that timed out (40 s)
    header,     // a line of multi-line print content (labels, date, balance id): kept, not a weight
    overload,   // the pan is over the balance's capacity: no reading (OL, -OL-, Overload)
    underload,  // the pan is lifted or under zero range: no reading (UL, -UL-, Underload)
    unknown,    // anything else (garbage): kept raw, counted as a bad line
};

const char* to_string(LineKind kind);

struct WeightReading {
    double value = 0.0;  // in `unit`, sign applied
    std::string unit;    // as the balance printed it: "g", "mg", "kg", "lb", ...
    bool stable = true;  // false when the balance printed '?'
    std::string legend;  // optional trailing legend: "TOTAL", "NET", "N", "G", "T", "00:00:15"
};

struct ParsedLine {
    LineKind kind = LineKind::unknown;
    std::string text;  // the printable text, trimmed (NUL and non-ASCII bytes removed)
    std::optional<WeightReading> weight;
};

// Classifies one line (without terminator). Never throws; hostile input gives `unknown`.
ParsedLine parse_line(std::string_view line);

// A printable, lossless rendering of raw bytes for storage: printable ASCII as is, backslash as
// "\\", every other byte as "\xNN".
std::string escape_raw(std::string_view bytes);
// The inverse of escape_raw. Returns nullopt on a malformed escape.
std::optional<std::string> unescape_raw(std::string_view text);

// Grams per unit for the mass units the Explorer can print; nullopt for non-mass units
// (ct is a mass unit: 0.2 g; "N" is force, not mass).
std::optional<double> grams_per_unit(std::string_view unit);
// A reading in grams: value times grams_per_unit(unit); nullopt for a unit that is not a mass.
// The one conversion from the balance's unit: the analysis, exports and reports all use it.
std::optional<double> to_grams(double value, std::string_view unit);

// ---- commands (host -> balance), each terminated with CR LF ---------------------------------

// The Explorer numbering (instruction manual, notes 2 and 3 of the command table).
// Scout balances number these differently: 1M/1U there mean other things.
enum class Unit : int { mg = 0, g = 1, kg = 2, ct = 3, oz = 4, ozt = 5, lb = 6 };
enum class Mode : int { weighing = 0, parts_counting = 1, percent = 2 };

std::string cmd(std::string_view token);      // token + CR LF, e.g. cmd("IP") == "IP\r\n"
std::string cmd_immediate_print();            // IP: print the displayed weight, stable or not
std::string cmd_print();                      // P: print, following the menu's stable-only setting
std::string cmd_stable_print();               // SP: print when stable (ES after 40 s)
std::string cmd_continuous_print();           // CP: stream continuously
std::string cmd_interval_print(int seconds);  // xP, 1..3600 s; throws std::invalid_argument
std::string cmd_stop_print();                 // 0P: end interval/continuous print
std::string cmd_zero();                       // Z
std::string cmd_tare();                       // T
std::string cmd_print_unit();                 // PU
std::string cmd_set_unit(Unit unit);          // xU
std::string cmd_set_unit(int index);          // xU, 0..20; throws std::invalid_argument
std::string cmd_set_mode(Mode mode);          // xM
std::string cmd_set_mode(int index);          // xM, 0..14; throws std::invalid_argument
std::string cmd_print_version();              // PV
std::string cmd_print_serial();               // PSN
std::string cmd_on();                         // ON: leave standby

// ---- balance side (used by the simulated balance) --------------------------------------------

enum class LineStyle {
    manual,  // as the manual's examples print: 11 characters before the unit
    spec,    // as the manual's field table specifies: a 10-character weight field
};

// Formats a weight line as the balance prints it, without terminator, e.g.
// "     192.21 g" (stable) or "     176.30 g ? 00:00:15". `decimals` digits after the point.
std::string format_weight_line(double value, std::string_view unit, bool stable, int decimals,
                               std::string_view legend = {}, LineStyle style = LineStyle::manual);

}  // namespace siloflux::daq::ohaus
