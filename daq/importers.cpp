#include "daq/importers.hpp"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <map>

#include "daq/base64.hpp"
#include "daq/ohaus_balance.hpp"
#include "daq/ohaus_protocol.hpp"

namespace siloflux::daq {

namespace {

std::optional<double> number(std::string s, bool decimal_comma) {
    auto b = s.find_first_not_of(" \t\"");
    auto e = s.find_last_not_of(" \t\"\r");
    if (b == std::string::npos) return std::nullopt;
    s = s.substr(b, e - b + 1);
    if (decimal_comma) std::replace(s.begin(), s.end(), ',', '.');
    double v = 0;
    auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (ec != std::errc{} || p != s.data() + s.size() || !std::isfinite(v)) return std::nullopt;
    return v;
}

// CSV fields, with quotes ("a, b" and "" for a quote inside).
std::vector<std::string> split(const std::string& line, char sep) {
    std::vector<std::string> out;
    std::string cur;
    bool quoted = false;
    for (std::size_t i = 0; i < line.size(); ++i) {
        const char c = line[i];
        if (c == '"') {
            if (quoted && i + 1 < line.size() && line[i + 1] == '"') {
                cur += '"';
                ++i;
            } else {
                quoted = !quoted;
            }
            continue;
        }
        if (c == sep && !quoted) {
            out.push_back(cur);
            cur.clear();
        } else if (c != '\r') {
            cur += c;
        }
    }
    out.push_back(cur);
    return out;
}

std::string lower_trim(std::string s) {
    auto b = s.find_first_not_of(" \t\"");
    auto e = s.find_last_not_of(" \t\"\r");
    if (b == std::string::npos) return "";
    s = s.substr(b, e - b + 1);
    std::transform(s.begin(), s.end(), s.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    return s;
}

// The lines of a text, whichever line ends it uses: LF, CR LF, or CR alone (older Mac software
// and some balance loggers).
std::vector<std::string> text_lines(const std::string& text) {
    std::vector<std::string> out;
    std::size_t i = 0;
    while (i < text.size()) {
        const std::size_t e = text.find_first_of("\r\n", i);
        if (e == std::string::npos) {
            out.push_back(text.substr(i));
            break;
        }
        out.push_back(text.substr(i, e - i));
        i = e + ((text[e] == '\r' && e + 1 < text.size() && text[e + 1] == '\n') ? 2 : 1);
    }
    return out;
}

// Exactly `n` digits at `s[i]`, as a number; advances i.
std::optional<int> digits(std::string_view s, std::size_t& i, std::size_t n) {
    if (i + n > s.size()) return std::nullopt;
    int v = 0;
    for (std::size_t k = 0; k < n; ++k) {
        const char c = s[i + k];
        if (c < '0' || c > '9') return std::nullopt;
        v = 10 * v + (c - '0');
    }
    i += n;
    return v;
}

// A date, 2026-01-05 or 05.01.2026, at s[i], in seconds from 1970-01-01; advances i. A date
// with slashes is refused in `why`: 01/05/2026 may be day/month or month/day.
std::optional<double> date_at(std::string_view s, std::size_t& i, std::string& why) {
    std::size_t k = i;
    int y = 0, m = 0, d = 0;
    if (auto yy = digits(s, k, 4); yy && k < s.size() && s[k] == '-') {
        ++k;
        auto mm = digits(s, k, 2);
        if (!mm || k >= s.size() || s[k] != '-') return std::nullopt;
        ++k;
        auto dd = digits(s, k, 2);
        if (!dd) return std::nullopt;
        y = *yy, m = *mm, d = *dd;
    } else {
        k = i;
        auto dd = digits(s, k, 2);
        if (!dd || k >= s.size() || (s[k] != '.' && s[k] != '/')) return std::nullopt;
        if (s[k] == '/') {
            why = "a date with slashes may be day/month or month/day: write it as 2026-01-05";
            return std::nullopt;
        }
        ++k;
        auto mm = digits(s, k, 2);
        if (!mm || k >= s.size() || s[k] != '.') return std::nullopt;
        ++k;
        auto year = digits(s, k, 4);
        if (!year) return std::nullopt;
        y = *year, m = *mm, d = *dd;
    }
    const std::chrono::year_month_day ymd{std::chrono::year{y},
                                          std::chrono::month{static_cast<unsigned>(m)},
                                          std::chrono::day{static_cast<unsigned>(d)}};
    if (!ymd.ok()) {
        why = fmt::format("there is no day {:04}-{:02}-{:02}", y, m, d);
        return std::nullopt;
    }
    i = k;
    return 86400.0 * static_cast<double>(std::chrono::sys_days{ymd}.time_since_epoch().count());
}

// A time of day, 13:05, 13:05:07 or 13:05:07.3 (a decimal comma too), at s[i], in seconds from
// midnight; advances i.
std::optional<double> time_of_day_at(std::string_view s, std::size_t& i) {
    std::size_t k = i;
    auto h = digits(s, k, 2);
    if (!h) {
        k = i;
        h = digits(s, k, 1);
    }
    if (!h || *h > 23 || k >= s.size() || s[k] != ':') return std::nullopt;
    ++k;
    auto mi = digits(s, k, 2);
    if (!mi || *mi > 59) return std::nullopt;
    double sec = 0;
    if (k < s.size() && s[k] == ':') {
        ++k;
        auto ss = digits(s, k, 2);
        if (!ss || *ss > 59) return std::nullopt;
        sec = *ss;
        if (k < s.size() && (s[k] == '.' || s[k] == ',')) {
            ++k;
            double scale = 0.1;
            const std::size_t from = k;
            for (; k < s.size() && s[k] >= '0' && s[k] <= '9'; ++k, scale /= 10)
                sec += (s[k] - '0') * scale;
            if (k == from) return std::nullopt;
        }
    }
    i = k;
    return 3600.0 * *h + 60.0 * *mi + sec;
}

// A time as a clock or a calendar writes it: a time of day (from midnight), or a date and a
// time (2026-01-05T10:00:00.000, a space for the T, a trailing Z or +01:00) from 1970-01-01
// UTC. `dated` says which. nullopt for anything else, with the reason in `why` when there is one.
struct ClockTime {
    double s = 0;
    bool dated = false;
};
std::optional<ClockTime> clock_time(const std::string& text, std::string& why) {
    const std::string t = lower_trim(text);
    std::size_t i = 0;
    ClockTime out;
    if (auto day = date_at(t, i, why)) {
        if (i >= t.size() || (t[i] != 't' && t[i] != ' ')) return std::nullopt;
        ++i;
        out.s = *day;
        out.dated = true;
    } else if (!why.empty()) {
        return std::nullopt;
    }
    auto tod = time_of_day_at(t, i);
    if (!tod) return std::nullopt;
    out.s += *tod;
    if (out.dated && i < t.size() && t[i] == 'z') {
        ++i;
    } else if (out.dated && i < t.size() && (t[i] == '+' || t[i] == '-')) {
        const double sign = t[i] == '+' ? 1 : -1;
        ++i;
        auto oh = digits(t, i, 2);
        if (!oh) return std::nullopt;
        if (i < t.size() && t[i] == ':') ++i;
        auto om = digits(t, i, 2);
        if (!om) return std::nullopt;
        out.s -= sign * (3600.0 * *oh + 60.0 * *om);
    }
    if (i != t.size()) return std::nullopt;
    return out;
}

// A mass as a logger writes it: a number, optionally followed by its unit and the balance's
// unstable mark ("12.34 g", "-0,02 g ?", "12.34g").
struct MassText {
    double value = 0;
    std::string unit;  // empty: none written
    bool unstable = false;
};
std::optional<MassText> mass_text(std::string s, bool decimal_comma) {
    s = lower_trim(s);
    MassText out;
    if (!s.empty() && s.back() == '?') {
        out.unstable = true;
        s = lower_trim(s.substr(0, s.size() - 1));
    }
    const std::size_t cut =
        s.find_first_not_of(decimal_comma ? "+-0123456789.,e" : "+-0123456789.e");
    if (cut != std::string::npos) {
        out.unit = lower_trim(s.substr(cut));
        s = s.substr(0, cut);
        if (out.unit.empty() || !daq::ohaus::grams_per_unit(out.unit)) return std::nullopt;
    }
    auto v = number(s, decimal_comma);
    if (!v) return std::nullopt;
    out.value = *v;
    return out;
}

// Text from the file, for a message: bytes that are not printable escaped, at most 60 shown.
std::string shown(const std::string& s) {
    std::string e = daq::ohaus::escape_raw(s);
    return e.size() > 60 ? e.substr(0, 60) + "..." : e;
}

std::optional<double> seconds_per(const std::string& unit) {
    if (unit == "s" || unit == "sec" || unit == "seconds") return 1.0;
    if (unit == "ms") return 1e-3;
    if (unit == "min") return 60.0;
    if (unit == "h") return 3600.0;
    return std::nullopt;
}

// The unit a column's header names: "mass (lb)", "time [ms]", "mass_kg", "t_s" (lower case).
std::optional<std::string> header_unit(const std::string& name) {
    if (!name.empty() && (name.back() == ')' || name.back() == ']')) {
        const auto open = name.find_last_of(name.back() == ')' ? '(' : '[');
        if (open != std::string::npos) {
            auto u = lower_trim(name.substr(open + 1, name.size() - open - 2));
            if (!u.empty()) return u;
        }
    }
    // A suffix only when it is a unit: "mass_kg", "t_ms"; not "time_stamp".
    const auto us = name.rfind('_');
    if (us != std::string::npos && us + 1 < name.size()) {
        auto u = name.substr(us + 1);
        if (seconds_per(u) || daq::ohaus::grams_per_unit(u)) return u;
    }
    return std::nullopt;
}

// A balance prints every 0.01 to 10 s: a record whose median interval is outside that has its
// times in another unit than they were read in. Refused, naming the unit that fits.
void check_interval(const ImportedTrial& t, const std::string& path, const std::string& col,
                    double read_scale) {
    std::vector<double> dt;
    for (std::size_t i = 1; i < t.lines.size(); ++i)
        if (t.lines[i].t_s > t.lines[i - 1].t_s) dt.push_back(t.lines[i].t_s - t.lines[i - 1].t_s);
    // Times that do not advance are not a record of a discharge (a column of one number: a
    // counter that overflowed, a date without its time): refused rather than stored.
    const std::size_t steps = t.lines.size() > 1 ? t.lines.size() - 1 : 0;
    if (steps > 0 && 2 * dt.size() < steps)
        throw BadFile(fmt::format(
            "{}: the time column '{}' does not advance: {} of its {} steps between readings are "
            "0; is it the right column, and in numbers?",
            path, shown(col), steps - dt.size(), steps));
    if (dt.empty()) return;
    std::nth_element(dt.begin(), dt.begin() + static_cast<std::ptrdiff_t>(dt.size() / 2), dt.end());
    const double median = dt[dt.size() / 2];
    if (median >= 0.01 && median <= 10) return;
    // The unit that brings the interval nearest 0.1 s (a balance's usual 10 Hz).
    const std::pair<const char*, double> units[] = {
        {"ms", 1e-3}, {"s", 1.0}, {"min", 60.0}, {"h", 3600.0}};
    const char* likely = "s";
    double best = INFINITY;
    for (const auto& [name, scale] : units) {
        const double d = std::abs(std::log10(median / read_scale * scale / 0.1));
        if (d < best) best = d, likely = name;
    }
    throw BadFile(fmt::format(
        "{}: the median interval between readings is {:g} s, which no balance prints at (0.01 "
        "to 10 s): the time column '{}' is likely in another unit; give --time-unit (if these "
        "numbers are {}: --time-unit {})",
        path, median, shown(col), likely, likely));
}

void check_time(double t, const std::string& path, int line) {
    if (!(t >= 0 && t < max_record_time_s))
        throw BadFile(fmt::format("{} line {}: the time {} s is outside 0 to {:g} s", path, line, t,
                                  max_record_time_s));
}

// A trial's pictures, as an export carries them (their bytes in base64).
void take_pictures(ImportedTrial& t, const nlohmann::json& pictures, const std::string& where) {
    if (!pictures.is_array()) return;
    for (const auto& p : pictures) {
        if (!p.is_object() || !p.contains("name") || !p["name"].is_string() ||
            !p.contains("png_base64") || !p["png_base64"].is_string())
            throw BadFile(fmt::format("{}: a picture without its name and png_base64", where));
        ImportedTrial::Picture pic;
        pic.name = p["name"].get<std::string>();
        if (p.contains("caption") && p["caption"].is_string())
            pic.caption = p["caption"].get<std::string>();
        if (p.contains("t_s") && p["t_s"].is_number()) pic.t_s = p["t_s"].get<double>();
        if (p.contains("created_utc") && p["created_utc"].is_string())
            pic.created_utc = p["created_utc"].get<std::string>();
        auto bytes = base64_decode(p["png_base64"].get<std::string>());
        if (!bytes)
            throw BadFile(fmt::format("{}: picture {}: png_base64 is not base64", where, pic.name));
        pic.bytes = std::move(*bytes);
        t.pictures.push_back(std::move(pic));
    }
}

// The documents of a format-2 export ("siloflux trial 2"): kept as JSON for the import, which
// checks each field; here only that they are there.
void take_documents(ImportedTrial& t, const nlohmann::json& documents, const std::string& where) {
    if (!documents.is_object() || !documents.contains("start") || !documents["start"].is_object())
        throw BadFile(fmt::format("{}: its documents have no start document", where));
    t.documents_json = documents.dump();
}

}  // namespace

ImportedTrial read_capture(const std::string& path) {
    std::ifstream f(path, std::ios::binary);
    if (!f) throw BadFile(fmt::format("cannot read {}", path));
    std::string line;
    if (!std::getline(f, line) || line.rfind("# siloflux capture 1", 0) != 0)
        throw BadFile(fmt::format(
            "{} is not a siloflux capture (its first line must be '# siloflux capture 1 ...')",
            path));
    struct Rec {
        char kind;
        double t;
        std::string text;
    };
    std::vector<Rec> recs;
    int no = 1;
    while (std::getline(f, line)) {
        ++no;
        if (line.empty()) continue;
        if (line.size() < 3 || (line[0] != 'R' && line[0] != 'S' && line[0] != 'E') ||
            line[1] != ' ')
            throw BadFile(
                fmt::format("{} line {}: a record starts with R, S or E and a space", path, no));
        auto sp = line.find(' ', 2);
        auto t =
            number(line.substr(2, sp == std::string::npos ? std::string::npos : sp - 2), false);
        if (!t) throw BadFile(fmt::format("{} line {}: the time is not a number", path, no));
        check_time(*t, path, no);
        if (!recs.empty() && *t < recs.back().t)
            throw BadFile(fmt::format("{} line {}: the time goes backwards", path, no));
        std::string text = sp == std::string::npos ? "" : line.substr(sp + 1);
        if (line[0] != 'E') {
            auto bytes = daq::ohaus::unescape_raw(text);
            if (!bytes)
                throw BadFile(fmt::format("{} line {}: a malformed escape in the bytes", path, no));
            text = *bytes;
        }
        recs.push_back({line[0], *t, text});
    }
    ImportedTrial out;
    out.format = "raw capture";
    double t_start = 0;
    std::size_t first = 0;
    for (std::size_t i = 0; i < recs.size(); ++i) {
        if (recs[i].kind != 'E') continue;
        if (recs[i].text == "recording_started") {
            t_start = recs[i].t;
            first = i + 1;
        } else if (recs[i].text.rfind("trial ", 0) == 0) {
            out.uid = recs[i].text.substr(6);
        }
    }
    daq::LineReceiver receiver;
    const auto origin = daq::Clock::time_point{};
    for (std::size_t i = first; i < recs.size(); ++i) {
        if (recs[i].kind != 'R') continue;
        auto stamp = origin + std::chrono::duration_cast<daq::Clock::duration>(
                                  std::chrono::duration<double>(recs[i].t));
        for (auto& l : receiver.push(recs[i].text, stamp))
            out.lines.push_back({recs[i].t - t_start, l.bytes});
    }
    out.invalid = receiver.invalid_frames();
    const bool any_reading = std::any_of(out.lines.begin(), out.lines.end(), [](const auto& l) {
        return daq::ohaus::parse_line(l.bytes).kind == daq::ohaus::LineKind::weight;
    });
    if (!any_reading)
        throw BadFile(
            fmt::format("{}: no reading after recording_started ({} lines): nothing to import",
                        path, out.lines.size()));
    return out;
}

namespace {

// What a CSV's header says: its separator, the columns found by their names, and the units.
struct CsvLayout {
    std::string header;  // as read, for messages
    char sep = ',';
    bool decimal_comma = false;
    std::vector<std::string> names;  // every column's name, lower case, trimmed
    bool headerless = false;         // the first line is data; names are "column 1" ...
    int time = -1, mass = -1;
    int date = -1;                                  // a date beside a time of day (Date, Datum)
    int unit = -1, stable = -1, raw = -1;           // optional columns
    int uid = -1, seq = -1, event = -1, note = -1;  // siloflux's own export
    int wall = -1, document = -1, value = -1;       // ... of format 2
    bool own = false;                               // a siloflux export
    std::optional<double> t_scale;  // seconds per time unit; none: told by the first time
    std::string mass_unit;
    bool time_unit_said = false;  // by --time-unit
    // What said the mass unit: "--unit", "the header", or empty (g, unless a value says).
    std::string mass_unit_by;

    const std::string& time_name() const { return names[static_cast<std::size_t>(time)]; }
    const std::string& mass_name() const { return names[static_cast<std::size_t>(mass)]; }
};

// A column's name before its unit: "zeit" of "zeit (s)", "mass" of "mass [kg]"; empty if none.
std::string name_before_unit(const std::string& name) {
    const auto cut = name.find_first_of("([");
    return cut != std::string::npos && cut > 0 ? lower_trim(name.substr(0, cut)) : std::string();
}

// The column `wanted` names, by its whole name, by its name before the unit (--time-col Zeit
// for "Zeit (s)"), or by its number (1 the first); refused when none does. Else the first of
// `candidates`, by its whole name, then by the name before its unit; -1 when none.
int find_column(const CsvLayout& l, const std::string& path, const std::string& wanted,
                std::initializer_list<const char*> candidates) {
    const auto& names = l.names;
    if (!wanted.empty()) {
        const std::string w = lower_trim(wanted);
        for (std::size_t i = 0; i < names.size(); ++i)
            if (names[i] == w) return static_cast<int>(i);
        for (std::size_t i = 0; i < names.size(); ++i)
            if (name_before_unit(names[i]) == w) return static_cast<int>(i);
        if (!w.empty() && w.find_first_not_of("0123456789") == std::string::npos) {
            const auto n = std::strtoul(w.c_str(), nullptr, 10);
            if (n >= 1 && n <= names.size()) return static_cast<int>(n - 1);
            throw BadFile(
                fmt::format("{}: no column {} (it has {}; 1 is the first)", path, w, names.size()));
        }
        if (l.headerless)
            throw BadFile(
                fmt::format("{} has no header row: give the column's number, not '{}' "
                            "(1 is the first)",
                            path, shown(wanted)));
        throw BadFile(fmt::format("{}: no column named '{}' (columns: {})", path, shown(wanted),
                                  shown(l.header)));
    }
    for (const char* c : candidates)
        for (std::size_t i = 0; i < names.size(); ++i)
            if (names[i] == c) return static_cast<int>(i);
    for (const char* c : candidates)
        for (std::size_t i = 0; i < names.size(); ++i)
            if (name_before_unit(names[i]) == c) return static_cast<int>(i);
    return -1;
}

// The time's unit: --time-unit, the header's, or (neither) seconds, epoch milliseconds found by
// their size. The mass's: --unit, the header's, or g. A header unit that is not understood, or
// that an option contradicts, is refused.
void csv_units(CsvLayout& l, const std::string& path, const CsvOptions& o) {
    const std::string& tn = l.time_name();
    const auto t_header = header_unit(tn);
    if (!o.time_unit.empty()) {
        l.time_unit_said = true;
        l.t_scale = seconds_per(o.time_unit);
        if (!l.t_scale)
            throw BadFile(
                fmt::format("--time-unit must be s, ms, min or h, not '{}'", shown(o.time_unit)));
        if (t_header && seconds_per(*t_header) != l.t_scale)
            throw BadFile(fmt::format("{}: the time column '{}' says {}, --time-unit says {}", path,
                                      shown(tn), shown(*t_header), shown(o.time_unit)));
    } else if (t_header) {
        l.t_scale = seconds_per(*t_header);
        if (!l.t_scale)
            throw BadFile(fmt::format(
                "{}: the time column '{}' gives the unit '{}', which is not s, ms, min or h: "
                "give --time-unit",
                path, shown(tn), shown(*t_header)));
    }
    const std::string& mn = l.mass_name();
    const auto m_header = header_unit(mn);
    std::string unit = o.unit;
    if (!unit.empty() && !daq::ohaus::grams_per_unit(unit))
        throw BadFile(fmt::format("--unit must be a mass unit (g, kg, mg, lb, oz ...), not '{}'",
                                  shown(unit)));
    if (m_header && !daq::ohaus::grams_per_unit(*m_header))
        throw BadFile(fmt::format(
            "{}: the mass column '{}' gives the unit '{}', which is not a mass unit siloflux "
            "knows (g, kg, mg, lb, oz, ct, ozt, dwt, gr): give --unit",
            path, shown(mn), shown(*m_header)));
    if (!unit.empty() && m_header && *m_header != unit)
        throw BadFile(fmt::format("{}: the mass column '{}' says {}, --unit says {}", path,
                                  shown(mn), shown(*m_header), shown(unit)));
    l.mass_unit = unit.empty() ? m_header.value_or("g") : unit;
    l.mass_unit_by = !unit.empty() ? "--unit" : m_header ? "the header" : "";
}

// The separator: the first of tab, semicolon and comma that splits the first lines (up to 5)
// into the same number of fields, at least two; a comma when none does. With semicolons or
// tabs a decimal comma is read as a point.
char find_separator(const std::vector<std::string>& lines) {
    for (const char sep : {'\t', ';', ','}) {
        std::size_t fields = 0;
        int seen = 0;
        bool same = true;
        for (const auto& line : lines) {
            if (line.find_first_not_of(" \t") == std::string::npos) continue;
            const std::size_t n = split(line, sep).size();
            if (seen == 0) fields = n;
            same = same && n == fields;
            if (++seen == 5) break;
        }
        if (seen > 0 && same && fields >= 2) return sep;
    }
    return ',';
}

// Whether a line is data, not a header: every field a number, a number with its mass unit, or
// a date or time of day.
bool is_data_line(const std::string& line, char sep, bool decimal_comma) {
    if (line.find_first_not_of(" \t") == std::string::npos) return false;
    for (const auto& field : split(line, sep)) {
        const std::string f = lower_trim(field);
        std::string why;
        std::size_t i = 0;
        if (f.empty() || mass_text(f, decimal_comma) || clock_time(f, why) ||
            (date_at(f, i, why) && i == f.size()))
            continue;
        return false;
    }
    return true;
}

// The first line's separator, columns and units; a first line that is data is no header, and
// its columns are then given by number.
CsvLayout csv_layout(const std::vector<std::string>& lines, const std::string& path,
                     const CsvOptions& o) {
    CsvLayout l;
    l.header = lines.front();
    l.sep = find_separator(lines);
    l.decimal_comma = l.sep != ',';
    const auto first = split(l.header, l.sep);
    l.headerless = is_data_line(l.header, l.sep, l.decimal_comma);
    for (std::size_t i = 0; i < first.size(); ++i)
        l.names.push_back(l.headerless ? fmt::format("column {}", i + 1) : lower_trim(first[i]));
    if (l.headerless && (o.time_col.empty() || o.mass_col.empty()))
        throw BadFile(fmt::format(
            "{} has no header row (its first line, '{}', is data): give the columns by number, "
            "--time-col N --mass-col N (1 is the first)",
            path, shown(l.header)));
    l.time = find_column(
        l, path, o.time_col,
        {"t_s",         "time_s",    "time (s)",   "t (s)",     "time [s]",  "time",
         "t",           "seconds",   "elapsed",    "elapsed_s", "t_ms",      "time_ms",
         "time (ms)",   "time [ms]", "time (min)", "t_min",     "timestamp", "time_stamp",
         "unix_time",   "epoch",     "epoch_ms",   "datetime",  "date time", "date/time",
         "time of day", "zeit",      "uhrzeit",    "zeitpunkt", "dauer",     "temps",
         "heure",       "tiempo",    "hora",       "tempo",     "tijd"});
    l.mass = find_column(
        l, path, o.mass_col,
        {"mass_g",    "mass (g)",  "mass [g]",     "weight_g", "weight (g)", "weight [g]",
         "value",     "mass",      "weight",       "reading",  "m_g",        "mass_kg",
         "mass (kg)", "mass [kg]", "weight (kg)",  "mass_mg",  "mass (mg)",  "net",
         "masse",     "gewicht",   "nettogewicht", "netto",    "wert",       "poids",
         "peso",      "massa",     "gewicht (g)"});
    if (l.time < 0 || l.mass < 0)
        throw BadFile(fmt::format("{}: found no {} column by its name in '{}': give {}", path,
                                  l.time < 0 && l.mass < 0 ? "time or mass"
                                  : l.time < 0             ? "time"
                                                           : "mass",
                                  shown(l.header),
                                  l.time < 0 && l.mass < 0 ? "--time-col and --mass-col"
                                  : l.time < 0             ? "--time-col"
                                                           : "--mass-col"));
    csv_units(l, path, o);
    auto column = [&](std::initializer_list<const char*> names) {
        return l.headerless ? -1 : find_column(l, path, "", names);
    };
    l.unit = column({"unit", "einheit", "unité", "unite", "unidad", "unità"});
    l.stable = column({"stable", "stabil"});
    l.raw = column({"raw"});
    l.date = column({"date", "datum", "fecha"});
    if (l.date == l.time) l.date = -1;
    // siloflux's own export: its trials by uid, their events, their times as recorded.
    l.uid = column({"trial_uid"}), l.seq = column({"seq"});
    l.event = column({"event"}), l.note = column({"note"});
    l.own = l.uid >= 0 && l.seq >= 0 && l.raw >= 0 && l.time_name() == "t_s";
    // Format 2 of the export: the documents of each trial in one row, the samples' wall times.
    l.wall = column({"wall_unix_s"}), l.document = column({"document"});
    l.value = column({"value"});
    return l;
}

// The data rows of a CSV, into one trial (another logger's file) or one per trial_uid
// (siloflux's export).
class CsvRows {
  public:
    CsvRows(CsvLayout layout, std::string path) : l_(std::move(layout)), path_(std::move(path)) {}

    void take(const std::string& row, int no) {
        if (row.find_first_not_of(" \t\r") == std::string::npos) return;
        auto v = split(row, l_.sep);
        if (v.size() != l_.names.size())
            throw BadFile(fmt::format("{} line {}: {} fields where the header has {}", path_, no,
                                      v.size(), l_.names.size()));
        const std::string uid = l_.own ? lower_trim(field(v, l_.uid)) : std::string();
        ImportedTrial& tr = trial_of(uid);
        if (l_.own && has(v, l_.document)) return take_documents_row(tr, v, no);
        if (l_.own && has(v, l_.event)) return take_event(tr, v, no);
        take_sample(tr, uid, v, no);
    }

    std::vector<ImportedTrial> finish() {
        for (auto& t : out_) {
            if (!l_.own) {
                t.format += time_note_;
                check_interval(t, path_, l_.time_name(), l_.t_scale.value_or(1.0));
            }
            if (t.documents_json.empty()) {
                t.stored.clear();  // an older export: the readings are parsed again
            } else {
                t.events.clear();  // the document's events, with their times of entry
            }
        }
        std::erase_if(out_, [](const ImportedTrial& t) { return t.lines.empty(); });
        if (out_.empty()) throw BadFile(fmt::format("{}: no data rows", path_));
        return std::move(out_);
    }

  private:
    static const std::string& field(const std::vector<std::string>& v, int i) {
        return v[static_cast<std::size_t>(i)];
    }
    static bool has(const std::vector<std::string>& v, int i) {
        return i >= 0 && !lower_trim(field(v, i)).empty();
    }

    ImportedTrial& trial_of(const std::string& uid) {
        auto [it, fresh] = by_uid_.try_emplace(uid, out_.size());
        if (fresh) {
            out_.emplace_back();
            out_.back().format = l_.own ? "siloflux CSV export" : "CSV import";
            out_.back().uid = uid;
        }
        return out_[it->second];
    }

    // A trial's documents, in the document column of a format-2 export.
    void take_documents_row(ImportedTrial& tr, const std::vector<std::string>& v, int no) {
        const std::string where = fmt::format("{} line {}", path_, no);
        auto doc = nlohmann::json::parse(field(v, l_.document), nullptr, false);
        if (!doc.is_object() || !doc.contains("format") || doc["format"] != "siloflux trial 2" ||
            !doc.contains("documents"))
            throw BadFile(
                fmt::format("{}: the document column holds no siloflux trial 2 document", where));
        take_documents(tr, doc["documents"], where);
        if (doc.contains("pictures")) take_pictures(tr, doc["pictures"], where);
    }

    void take_event(ImportedTrial& tr, const std::vector<std::string>& v, int no) {
        ImportEvent e;
        e.kind = field(v, l_.event);
        e.note = l_.note >= 0 ? field(v, l_.note) : std::string();
        if (auto t = number(field(v, l_.time), false)) {
            check_time(*t, path_, no);
            e.t_s = *t;
        }
        tr.events.push_back(std::move(e));
    }

    // A row's time in seconds: an export's as recorded, another logger's from its first row.
    double sample_time(double t, int no) {
        if (!l_.t_scale) {  // no unit said: seconds, or epoch milliseconds by their size
            l_.t_scale = 1.0;
            if (std::abs(t) >= 1e11 && std::abs(t) < 1e14) {
                l_.t_scale = 1e-3;
                time_note_ = " (times read as epoch milliseconds)";
            }
        }
        double ts = t * *l_.t_scale;
        if (!std::isfinite(ts))
            throw BadFile(fmt::format("{} line {}: the time {} is not finite", path_, no, t));
        if (l_.own) {
            check_time(ts, path_, no);  // the recorded times, as they were
            return ts;
        }
        if (std::isnan(t0_)) t0_ = ts;
        if (ts - t0_ >= max_record_time_s || ts < t0_)
            throw BadFile(fmt::format(
                "{} line {}: the time {} s is more than {:g} s after the first row, or before it",
                path_, no, t, max_record_time_s));
        return ts - t0_;
    }

    // A row's time as written: a number (in the column's unit), or a clock's time (a time of
    // day, with the date column's date when there is one, or a date and time), in seconds.
    // One column holds one kind: a number among times of day is refused, and so is the reverse.
    double row_time(const std::vector<std::string>& v, int no) {
        const std::string& text = field(v, l_.time);
        if (kind_ != TimeKind::clock) {
            if (auto t = number(text, l_.decimal_comma)) {
                kind_ = TimeKind::number;
                return sample_time(*t, no);
            }
        }
        std::string why;
        const auto c = kind_ == TimeKind::number ? std::nullopt : clock_time(text, why);
        if (!c)
            throw BadFile(fmt::format(
                "{} line {}: the time '{}' is not {}{}", path_, no, shown(text),
                kind_ == TimeKind::number  ? "a number, as the rows before it are"
                : kind_ == TimeKind::clock ? "a time of day or a date and time, as the rows "
                                             "before it are"
                                           : "a number, a time of day or a date and time",
                why.empty() ? "" : ": " + why));
        if (l_.time_unit_said && l_.t_scale != 1.0)
            throw BadFile(
                fmt::format("{} line {}: the time '{}' is a clock's time, not a number "
                            "in the unit --time-unit says: leave --time-unit out",
                            path_, no, shown(text)));
        kind_ = TimeKind::clock;
        l_.t_scale = 1.0;  // a clock's time is in seconds
        double t = c->s;
        if (!c->dated && l_.date >= 0) {
            std::size_t i = 0;
            const std::string d = lower_trim(field(v, l_.date));
            const auto day = date_at(d, i, why);
            if (!day || i != d.size())
                throw BadFile(fmt::format(
                    "{} line {}: the date '{}' is not a date like "
                    "2026-01-05 or 05.01.2026{}",
                    path_, no, shown(field(v, l_.date)), why.empty() ? "" : ": " + why));
            t += *day;
        } else if (!c->dated) {
            // A time of day with no date: past midnight it starts again from 0.
            if (!std::isnan(last_clock_) && t + day_offset_ < last_clock_ - 43200)
                day_offset_ += 86400;
            t += day_offset_;
            last_clock_ = t;
        }
        return sample_time(t, no);
    }

    void take_sample(ImportedTrial& tr, const std::string& uid, const std::vector<std::string>& v,
                     int no) {
        const double ts = row_time(v, no);
        auto mt = mass_text(field(v, l_.mass), l_.decimal_comma);
        if (!mt)
            throw BadFile(fmt::format("{} line {}: the mass '{}' is not a number", path_, no,
                                      shown(field(v, l_.mass))));
        auto [lt, fresh] = last_.try_emplace(uid, ts);
        if (!fresh && ts < lt->second)
            throw BadFile(fmt::format("{} line {}: the time goes back ({} s after {} s)", path_, no,
                                      ts, lt->second));
        lt->second = ts;
        std::string u = l_.unit >= 0 ? lower_trim(field(v, l_.unit)) : l_.mass_unit;
        if (l_.unit >= 0 && !daq::ohaus::grams_per_unit(u))
            throw BadFile(
                fmt::format("{} line {}: the unit '{}' is not a mass unit", path_, no, shown(u)));
        // A unit written with the value: it must be the one the column, its header or --unit
        // says, when one says one.
        if (!mt->unit.empty()) {
            const bool said = l_.unit >= 0 || !l_.mass_unit_by.empty();
            if (said && mt->unit != u)
                throw BadFile(fmt::format("{} line {}: the mass '{}' is in {}, but {} says {}",
                                          path_, no, shown(field(v, l_.mass)), mt->unit,
                                          l_.unit >= 0 ? "its unit column" : l_.mass_unit_by, u));
            u = mt->unit;
        }
        bool stable = !mt->unstable;
        if (l_.stable >= 0) {
            auto s = lower_trim(field(v, l_.stable));
            stable = !(s == "0" || s == "false" || s == "no" || s == "?");
        }
        if (l_.own && l_.wall >= 0 && l_.value >= 0) take_stored(tr, v, ts, stable, no);
        if (l_.raw >= 0) {
            auto raw = daq::ohaus::unescape_raw(field(v, l_.raw));
            if (raw && daq::ohaus::parse_line(*raw).weight) {
                tr.lines.push_back({ts, *raw});
                return;
            }
        }
        // Enough decimals that the line parses back to the CSV's value.
        int decimals = u == "kg" ? 9 : u == "mg" ? 3 : 6;
        tr.lines.push_back({ts, daq::ohaus::format_weight_line(mt->value, u, stable, decimals)});
    }

    // The sample as stored, for a format-2 export.
    void take_stored(ImportedTrial& tr, const std::vector<std::string>& v, double ts, bool stable,
                     int no) {
        ImportedTrial::StoredSample x;
        auto seq = number(field(v, l_.seq), false);
        auto wall = number(field(v, l_.wall), false);
        auto value = number(field(v, l_.value), false);
        if (!seq || *seq != std::floor(*seq) || !wall || !value)
            throw BadFile(fmt::format("{} line {}: a sample without its seq, wall_unix_s and value",
                                      path_, no));
        x.seq = static_cast<std::int64_t>(*seq);
        x.t_s = ts, x.wall_unix_s = *wall, x.value = *value;
        x.unit = l_.unit >= 0 ? field(v, l_.unit) : l_.mass_unit;
        x.stable = stable;
        x.raw = field(v, l_.raw);
        tr.stored.push_back(std::move(x));
    }

    CsvLayout l_;
    std::string path_;
    std::vector<ImportedTrial> out_;
    std::map<std::string, std::size_t> by_uid_;
    double t0_ = NAN;                     // another logger's first time
    std::map<std::string, double> last_;  // per trial: the last sample's time
    std::string time_note_;
    enum class TimeKind { unknown, number, clock };
    TimeKind kind_ = TimeKind::unknown;         // the time column's, told by its first row
    double last_clock_ = NAN, day_offset_ = 0;  // times of day without a date
};

}  // namespace

std::vector<ImportedTrial> read_csv(const std::string& path, const CsvOptions& o) {
    std::ifstream f(path, std::ios::binary);
    if (!f) throw BadFile(fmt::format("cannot read {}", path));
    std::string text((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    if (text.compare(0, 3, "\xEF\xBB\xBF") == 0) text.erase(0, 3);  // UTF-8 BOM
    const auto lines = text_lines(text);
    if (lines.empty()) throw BadFile(fmt::format("{} is empty", path));
    const auto layout = csv_layout(lines, path, o);
    const std::size_t first = layout.headerless ? 0 : 1;
    CsvRows rows(layout, path);
    for (std::size_t i = first; i < lines.size(); ++i) rows.take(lines[i], static_cast<int>(i) + 1);
    return rows.finish();
}

std::vector<ImportedTrial> read_json_export(const std::string& path) {
    std::ifstream f(path, std::ios::binary);
    if (!f) throw BadFile(fmt::format("cannot read {}", path));
    nlohmann::json doc = nlohmann::json::parse(f, nullptr, false);
    if (doc.is_discarded())
        throw BadFile(fmt::format("{} is not JSON (nor a siloflux capture or CSV)", path));
    if (doc.is_object()) doc = nlohmann::json::array({doc});
    if (!doc.is_array() || doc.empty())
        throw BadFile(
            fmt::format("{}: a siloflux JSON export is a trial or an array of them", path));
    std::vector<ImportedTrial> out;
    int k = 0;
    for (const auto& j : doc) {
        ++k;
        const std::string where = fmt::format("{}: trial {} of {}", path, k, doc.size());
        if (!j.is_object() || !j.contains("uid") || !j["uid"].is_string() ||
            !j.contains("samples") || !j["samples"].is_array())
            throw BadFile(fmt::format(
                "{}: not a trial of siloflux's JSON export (it needs 'uid' and 'samples')", where));
        ImportedTrial t;
        t.format = "siloflux JSON export";
        t.uid = j["uid"].get<std::string>();
        auto text = [&](const char* key) {
            return j.contains(key) && j[key].is_string() ? j[key].get<std::string>()
                                                         : std::string();
        };
        auto num = [&](const char* key) -> std::optional<double> {
            if (!j.contains(key) || !j[key].is_number()) return std::nullopt;
            return j[key].get<double>();
        };
        t.grain = text("grain"), t.aperture = text("aperture"), t.silo = text("silo");
        t.operator_name = text("operator"), t.notes = text("notes");
        t.copy_of_uid = text("copy_of_uid");
        t.fill_kg = num("fill_kg");
        t.time_scale = num("time_scale");
        if (j.contains("settings") && j["settings"].is_object())
            t.settings_json = j["settings"].dump();
        struct Timed {
            double t;
            int order;
            std::string bytes;
        };
        std::vector<Timed> lines;
        auto take = [&](const nlohmann::json& rows, const char* what, int order) {
            double prev = -1;
            for (const auto& r : rows) {
                if (!r.is_object() || !r.contains("t_s") || !r["t_s"].is_number() ||
                    !r.contains("raw") || !r["raw"].is_string())
                    throw BadFile(fmt::format("{}: a {} without t_s and raw", where, what));
                const double ts = r["t_s"].get<double>();
                if (!(ts >= 0 && ts < max_record_time_s))
                    throw BadFile(fmt::format("{}: a {} at {} s, outside 0 to {:g} s", where, what,
                                              ts, max_record_time_s));
                if (order == 0 && ts < prev)
                    throw BadFile(
                        fmt::format("{}: the {}s' times go back at {} s", where, what, ts));
                prev = ts;
                auto raw = daq::ohaus::unescape_raw(r["raw"].get<std::string>());
                if (!raw)
                    throw BadFile(fmt::format("{}: a {} with a malformed raw line", where, what));
                lines.push_back({ts, order, *raw});
            }
        };
        take(j["samples"], "sample", 0);
        if (j.contains("raw_lines") && j["raw_lines"].is_array())
            take(j["raw_lines"], "raw line", 1);
        // As the replay orders them: by time, the readings first at equal times.
        std::stable_sort(lines.begin(), lines.end(), [](const Timed& a, const Timed& b) {
            return a.t < b.t || (a.t == b.t && a.order < b.order);
        });
        for (auto& l : lines) t.lines.push_back({l.t, std::move(l.bytes)});
        if (j.contains("events") && j["events"].is_array())
            for (const auto& e : j["events"]) {
                if (!e.is_object() || !e.contains("kind") || !e["kind"].is_string())
                    throw BadFile(fmt::format("{}: an event without its kind", where));
                ImportEvent ev;
                ev.kind = e["kind"].get<std::string>();
                if (e.contains("note") && e["note"].is_string())
                    ev.note = e["note"].get<std::string>();
                if (e.contains("t_s") && e["t_s"].is_number()) ev.t_s = e["t_s"].get<double>();
                t.events.push_back(std::move(ev));
            }
        if (j.contains("pictures")) take_pictures(t, j["pictures"], where);
        if (text("format") == "siloflux trial 2") {
            if (!j.contains("documents"))
                throw BadFile(fmt::format("{}: a siloflux trial 2 without its documents", where));
            take_documents(t, j["documents"], where);
            for (const auto& r : j["samples"]) {
                auto field = [&](const char* key, bool (nlohmann::json::*is)() const noexcept) {
                    if (!r.contains(key) || !(r[key].*is)())
                        throw BadFile(fmt::format("{}: a sample without its {}", where, key));
                    return r[key];
                };
                ImportedTrial::StoredSample x;
                x.seq = field("seq", &nlohmann::json::is_number_integer).get<std::int64_t>();
                x.t_s = field("t_s", &nlohmann::json::is_number).get<double>();
                x.wall_unix_s = field("wall_unix_s", &nlohmann::json::is_number).get<double>();
                x.value = field("value", &nlohmann::json::is_number).get<double>();
                x.unit = field("unit", &nlohmann::json::is_string).get<std::string>();
                x.stable = field("stable", &nlohmann::json::is_boolean).get<bool>();
                x.raw = field("raw", &nlohmann::json::is_string).get<std::string>();
                t.stored.push_back(std::move(x));
            }
        }
        if (t.lines.empty()) throw BadFile(fmt::format("{}: no samples", where));
        out.push_back(std::move(t));
    }
    return out;
}

std::string detect_format(const std::string& path) {
    std::ifstream f(path, std::ios::binary);
    std::string first;
    if (!std::getline(f, first)) return "csv";
    if (first.rfind("# siloflux capture", 0) == 0) return "capture";
    auto b = first.find_first_not_of(" \t\r\xEF\xBB\xBF");
    if (b != std::string::npos && (first[b] == '{' || first[b] == '[')) return "json";
    return "csv";
}

}  // namespace siloflux::daq
