#include "daq/ohaus_protocol.hpp"

#include <fmt/format.h>

#include <array>
#include <charconv>
#include <cmath>
#include <stdexcept>
#include <vector>

namespace siloflux::daq::ohaus {

void LineFramer::push(std::string_view bytes) {
    if (pos_ > 0) {  // the lines already returned are dropped before the buffer grows
        buf_.erase(0, pos_);
        pos_ = 0;
    }
    buf_.append(bytes);
}

Frame LineFramer::next() {
    for (;;) {
        const std::string_view rest = std::string_view(buf_).substr(pos_);
        const std::size_t end = rest.find_first_of("\r\n");
        if (discarding_) {
            if (end == std::string_view::npos) {  // still inside the overflow: drop it all
                buf_.clear();
                pos_ = 0;
                return {};
            }
            discarding_ = false;  // the overflow ends with its terminator
            pos_ += end + 1;
            continue;
        }
        if (end == std::string_view::npos) {
            if (rest.size() <= max_line_) return {};
            ++overflows_;  // too long to be a line: one bad line, whatever follows up to CR/LF
            discarding_ = true;
            buf_.clear();
            pos_ = 0;
            return {FrameStatus::invalid, {}};
        }
        pos_ += end + 1;
        if (end > max_line_) {  // a complete but over-long run: one bad line
            ++overflows_;
            return {FrameStatus::invalid, {}};
        }
        return {FrameStatus::line, rest.substr(0, end)};
    }
}

void LineFramer::reset() {
    buf_.clear();
    pos_ = 0;
    discarding_ = false;
}

const char* to_string(LineKind kind) {
    switch (kind) {
        case LineKind::empty:
            return "empty";
        case LineKind::weight:
            return "weight";
        case LineKind::ok:
            return "ok";
        case LineKind::error:
            return "error";
        case LineKind::header:
            return "header";
        case LineKind::overload:
            return "overload";
        case LineKind::underload:
            return "underload";
        case LineKind::unknown:
            return "unknown";
    }
    return "unknown";
}

namespace {

bool is_digit(char c) { return c >= '0' && c <= '9'; }
bool is_alpha(char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z'); }

std::vector<std::string_view> tokens(std::string_view s) {
    std::vector<std::string_view> out;
    std::size_t i = 0;
    while (i < s.size()) {
        while (i < s.size() && s[i] == ' ') ++i;
        std::size_t j = i;
        while (j < s.size() && s[j] != ' ') ++j;
        if (j > i) out.push_back(s.substr(i, j - i));
        i = j;
    }
    return out;
}

// A magnitude as the balance prints it: digits, an optional point and decimals, and on verified
// balances one decimal wrapped in brackets ("1234.[5]"). Returns nullopt for anything else.
std::optional<double> parse_magnitude(std::string_view tok) {
    if (tok.empty() || tok.size() > 16) return std::nullopt;
    std::string digits;
    bool point = false, any_digit = false, bracket = false, bracket_done = false;
    for (std::size_t i = 0; i < tok.size(); ++i) {
        char c = tok[i];
        if (is_digit(c)) {
            if (bracket_done) return std::nullopt;
            digits += c;
            any_digit = true;
        } else if (c == '.' && !point && !bracket) {
            point = true;
            digits += c;
        } else if (c == '[' && point && !bracket && !bracket_done) {
            bracket = true;
        } else if (c == ']' && bracket && !bracket_done) {
            bracket_done = true;
        } else {
            return std::nullopt;
        }
    }
    if (!any_digit || (bracket && !bracket_done)) return std::nullopt;
    double v = 0.0;
    auto [ptr, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), v);
    if (ec != std::errc{} || ptr != digits.data() + digits.size()) return std::nullopt;
    return v;
}

bool is_unit_token(std::string_view tok) {
    if (tok.empty() || tok.size() > 7) return false;
    for (char c : tok)
        if (!is_alpha(c) && c != '%') return false;
    return true;
}

bool is_clock(std::string_view t) {  // hh:mm:ss
    return t.size() == 8 && is_digit(t[0]) && is_digit(t[1]) && t[2] == ':' && is_digit(t[3]) &&
           is_digit(t[4]) && t[5] == ':' && is_digit(t[6]) && is_digit(t[7]);
}

bool is_date(std::string_view t) {  // mm/dd/yyyy or dd/mm/yyyy or yyyy-mm-dd
    if (t.size() != 10) return false;
    int digits = 0;
    for (char c : t) digits += is_digit(c) ? 1 : 0;
    return digits == 8 && ((t[2] == '/' && t[5] == '/') || (t[4] == '-' && t[7] == '-'));
}

bool is_legend(std::string_view t) {
    static constexpr std::array<std::string_view, 6> words{"TOTAL", "NET", "N", "G", "T", "GROSS"};
    for (auto w : words)
        if (t == w) return true;
    return is_clock(t);
}

}  // namespace

ParsedLine parse_line(std::string_view line) {
    ParsedLine out;
    // Bytes outside printable ASCII before the first or after the last printable character
    // (NUL padding, a Latin-1 byte after a reset, leftovers of a broken line) are dropped. Inside
    // the line they may have replaced a digit, so such a line is never taken for a weight.
    auto printable = [](unsigned char c) { return c >= 0x20 && c < 0x7f; };
    std::size_t first = 0, last = line.size();
    while (first < last && !printable(static_cast<unsigned char>(line[first]))) ++first;
    while (last > first && !printable(static_cast<unsigned char>(line[last - 1]))) --last;
    bool junk = false;
    std::string text;
    text.reserve(last - first);
    for (std::size_t k = first; k < last; ++k) {
        auto c = static_cast<unsigned char>(line[k]);
        if (printable(c)) {
            text += static_cast<char>(c);
        } else {
            text += ' ';
            if (c != '\t') junk = true;
        }
    }
    std::size_t b = text.find_first_not_of(' ');
    if (b == std::string::npos) {
        out.kind = LineKind::empty;
        return out;
    }
    std::size_t e = text.find_last_not_of(' ');
    out.text = text.substr(b, e - b + 1);
    if (out.text == "OK!") {
        out.kind = LineKind::ok;
        return out;
    }
    if (out.text == "ES") {
        out.kind = LineKind::error;
        return out;
    }
    // Overload and underload. OHAUS documents the display's marker, not its serial form: the
    // forms other balances and drivers print are taken (OL, -OL-, O-L, Overload; the same with
    // U), letters and dashes only, whatever the case; a line with a digit is never one.
    if (!junk) {
        std::string word;
        bool other = false;
        for (char ch : out.text) {
            if (ch == '-' || ch == ' ' || ch == '*') continue;
            if (!std::isalpha(static_cast<unsigned char>(ch))) other = true;
            word += static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
        }
        if (!other && (word == "OL" || word == "OVERLOAD")) {
            out.kind = LineKind::overload;
            return out;
        }
        if (!other && (word == "UL" || word == "UNDERLOAD")) {
            out.kind = LineKind::underload;
            return out;
        }
    }

    auto tok = tokens(out.text);
    std::size_t i = 0;
    double sign = 1.0;
    std::string_view num = tok[0];
    if (num == "-" || num == "+") {  // a sign separated from the digits by spaces
        sign = num == "-" ? -1.0 : 1.0;
        ++i;
        if (i >= tok.size()) {
            out.kind = LineKind::unknown;
            return out;
        }
        num = tok[i];
    } else if (num.size() > 1 && (num[0] == '-' || num[0] == '+')) {
        sign = num[0] == '-' ? -1.0 : 1.0;
        num.remove_prefix(1);
    }
    auto magnitude = parse_magnitude(num);
    if (!magnitude) {
        // Not a reading. Labelled or dated lines of multi-line print content are headers,
        // provided no line noise was stripped from them; everything else is unknown.
        std::string_view lead = tok[0];
        bool labelled = is_alpha(lead[0]) || lead.back() == ':';
        bool dated = is_date(lead) || is_clock(lead);
        out.kind = (!junk && (labelled || dated)) ? LineKind::header : LineKind::unknown;
        return out;
    }
    ++i;
    if (i >= tok.size() || !is_unit_token(tok[i])) {
        out.kind = LineKind::unknown;  // a bare number: the unit is part of every weight line
        return out;
    }
    WeightReading w;
    w.value = sign * *magnitude;
    if (w.value == 0.0) w.value = 0.0;  // no negative zero
    w.unit = std::string(tok[i]);
    ++i;
    std::vector<std::string_view> legend;
    for (; i < tok.size(); ++i) {
        std::string_view t = tok[i];
        if (!t.empty() && t[0] == '?' && w.stable && legend.empty()) {
            w.stable = false;  // '?' = unstable (or below minimum weight); "?N" on some models
            t.remove_prefix(1);
            if (t.empty()) continue;
        }
        if (!is_legend(t)) {
            out.kind = LineKind::unknown;
            return out;
        }
        legend.push_back(t);
    }
    for (std::size_t k = 0; k < legend.size(); ++k) {
        if (k) w.legend += ' ';
        w.legend += legend[k];
    }
    out.kind = junk ? LineKind::unknown : LineKind::weight;
    if (!junk) out.weight = std::move(w);
    return out;
}

std::string escape_raw(std::string_view bytes) {
    std::string out;
    out.reserve(bytes.size());
    for (unsigned char c : bytes) {
        if (c == '\\') {
            out += "\\\\";
        } else if (c >= 0x20 && c < 0x7f) {
            out += static_cast<char>(c);
        } else {
            out += fmt::format("\\x{:02X}", c);
        }
    }
    return out;
}

std::optional<std::string> unescape_raw(std::string_view text) {
    std::string out;
    for (std::size_t i = 0; i < text.size(); ++i) {
        if (text[i] != '\\') {
            out += text[i];
            continue;
        }
        if (i + 1 < text.size() && text[i + 1] == '\\') {
            out += '\\';
            ++i;
            continue;
        }
        if (i + 3 < text.size() && text[i + 1] == 'x') {
            unsigned v = 0;
            auto [p, ec] = std::from_chars(text.data() + i + 2, text.data() + i + 4, v, 16);
            if (ec != std::errc{} || p != text.data() + i + 4) return std::nullopt;
            out += static_cast<char>(v);
            i += 3;
            continue;
        }
        return std::nullopt;
    }
    return out;
}

std::optional<double> grams_per_unit(std::string_view unit) {
    if (unit == "g") return 1.0;
    if (unit == "mg") return 1e-3;
    if (unit == "kg") return 1e3;
    if (unit == "ct") return 0.2;
    if (unit == "oz") return 28.349523125;
    if (unit == "ozt") return 31.1034768;
    if (unit == "lb") return 453.59237;
    if (unit == "dwt") return 1.55517384;
    if (unit == "grain" || unit == "gr" || unit == "GN") return 0.06479891;
    return std::nullopt;
}

std::optional<double> to_grams(double value, std::string_view unit) {
    auto g = grams_per_unit(unit);
    if (!g) return std::nullopt;
    return value * *g;
}

std::string cmd(std::string_view token) { return std::string(token) + "\r\n"; }
std::string cmd_immediate_print() { return cmd("IP"); }
std::string cmd_print() { return cmd("P"); }
std::string cmd_stable_print() { return cmd("SP"); }
std::string cmd_continuous_print() { return cmd("CP"); }
std::string cmd_interval_print(int seconds) {
    if (seconds < 1 || seconds > 3600)
        throw std::invalid_argument(
            fmt::format("interval print takes 1 to 3600 s, not {} (0P stops it)", seconds));
    return cmd(fmt::format("{}P", seconds));
}
std::string cmd_stop_print() { return cmd("0P"); }
std::string cmd_zero() { return cmd("Z"); }
std::string cmd_tare() { return cmd("T"); }
std::string cmd_print_unit() { return cmd("PU"); }
std::string cmd_set_unit(Unit unit) { return cmd_set_unit(static_cast<int>(unit)); }
std::string cmd_set_unit(int index) {
    if (index < 0 || index > 20)
        throw std::invalid_argument(fmt::format("Explorer unit index is 0..20, not {}", index));
    return cmd(fmt::format("{}U", index));
}
std::string cmd_set_mode(Mode mode) { return cmd_set_mode(static_cast<int>(mode)); }
std::string cmd_set_mode(int index) {
    if (index < 0 || index > 14)
        throw std::invalid_argument(fmt::format("Explorer mode index is 0..14, not {}", index));
    return cmd(fmt::format("{}M", index));
}
std::string cmd_print_version() { return cmd("PV"); }
std::string cmd_print_serial() { return cmd("PSN"); }
std::string cmd_on() { return cmd("ON"); }

std::string format_weight_line(double value, std::string_view unit, bool stable, int decimals,
                               std::string_view legend, LineStyle style) {
    double scale = std::pow(10.0, decimals);
    double rounded = std::round(value * scale) / scale;
    if (rounded == 0.0) rounded = 0.0;  // never print "-0.00"
    if (style == LineStyle::manual) {
        std::string s = fmt::format("{:>11.{}f} {}", rounded, decimals, unit);
        if (legend.empty()) {
            if (!stable) s += " ?";
        } else {
            s += fmt::format(" {} {}", stable ? ' ' : '?', legend);
        }
        return s;
    }
    return fmt::format("{:>10.{}f} {:<5} {} {:<10}", rounded, decimals, unit, stable ? ' ' : '?',
                       legend);
}

}  // namespace siloflux::daq::ohaus
