// import (raw captures and CSV files), reparse, replay.
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <SQLiteCpp/Statement.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <thread>

#include "apps/acquisition.hpp"
#include "apps/cli.hpp"
#include "apps/importers.hpp"
#include "apps/line_recorder.hpp"
#include "apps/trial_analysis.hpp"
#include "daq/ohaus_balance.hpp"
#include "daq/pty.hpp"
#include "daq/simulated_balance.hpp"
#include "db/catalog.hpp"
#include "db/trials.hpp"

namespace siloflux::app {

namespace {

using Line = ImportLine;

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

std::vector<std::string> split(const std::string& line, char sep) {
    std::vector<std::string> out;
    std::string cur;
    bool quoted = false;
    for (char c : line) {
        if (c == '"') {
            quoted = !quoted;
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

}  // namespace

// A raw capture: the received bytes after "recording_started", through the same framer and
// parser as the driver.
std::vector<Line> read_capture(const std::string& path, std::uint64_t& invalid) {
    std::ifstream f(path);
    if (!f) throw UsageError(fmt::format("cannot read {}", path));
    std::string line;
    if (!std::getline(f, line) || line.rfind("# siloflux capture 1", 0) != 0)
        throw UsageError(fmt::format(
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
            throw UsageError(
                fmt::format("{} line {}: a record starts with R, S or E and a space", path, no));
        auto sp = line.find(' ', 2);
        auto t =
            number(line.substr(2, sp == std::string::npos ? std::string::npos : sp - 2), false);
        if (!t) throw UsageError(fmt::format("{} line {}: the time is not a number", path, no));
        if (*t < 0 || *t >= max_record_time_s)
            throw UsageError(fmt::format("{} line {}: the time {} s is outside 0 to {:g} s", path,
                                         no, *t, max_record_time_s));
        if (!recs.empty() && *t < recs.back().t)
            throw UsageError(fmt::format("{} line {}: the time goes backwards", path, no));
        std::string text = sp == std::string::npos ? "" : line.substr(sp + 1);
        if (line[0] != 'E') {
            auto bytes = daq::ohaus::unescape_raw(text);
            if (!bytes)
                throw UsageError(
                    fmt::format("{} line {}: a malformed escape in the bytes", path, no));
            text = *bytes;
        }
        recs.push_back({line[0], *t, text});
    }
    double t_start = 0;
    std::size_t first = 0;
    for (std::size_t i = 0; i < recs.size(); ++i)
        if (recs[i].kind == 'E' && recs[i].text == "recording_started") {
            t_start = recs[i].t;
            first = i + 1;
        }
    daq::LineReceiver framer;
    const auto origin = daq::Clock::time_point{};
    std::vector<Line> out;
    for (std::size_t i = first; i < recs.size(); ++i) {
        if (recs[i].kind != 'R') continue;
        auto stamp = origin + std::chrono::duration_cast<daq::Clock::duration>(
                                  std::chrono::duration<double>(recs[i].t));
        for (auto& l : framer.push(recs[i].text, stamp))
            out.push_back({recs[i].t - t_start, l.bytes});
    }
    invalid = framer.invalid_frames();
    return out;
}

// A CSV of time and mass (a spreadsheet, another logger, siloflux's own export): turned into
// balance lines in the manual's format, so that the same parser and recorder take them.
std::vector<Line> read_csv(const std::string& path, const CsvOptions& o) {
    std::ifstream f(path);
    if (!f) throw UsageError(fmt::format("cannot read {}", path));
    std::string header;
    if (!std::getline(f, header)) throw UsageError(fmt::format("{} is empty", path));
    if (header.size() >= 3 && header.compare(0, 3, "\xEF\xBB\xBF") == 0)
        header.erase(0, 3);  // UTF-8 BOM
    char sep = ',';
    auto count = [&](char c) { return std::count(header.begin(), header.end(), c); };
    if (count('\t') > count(sep)) sep = '\t';
    if (count(';') > count(sep)) sep = ';';
    const bool decimal_comma = sep != ',';
    auto cols = split(header, sep);
    std::vector<std::string> names;
    for (auto& c : cols) names.push_back(lower_trim(c));
    auto find = [&](const std::string& wanted,
                    std::initializer_list<const char*> candidates) -> int {
        if (!wanted.empty()) {
            for (std::size_t i = 0; i < names.size(); ++i)
                if (names[i] == lower_trim(wanted)) return static_cast<int>(i);
            throw UsageError(
                fmt::format("{}: no column named '{}' (columns: {})", path, wanted, header));
        }
        for (const char* c : candidates)
            for (std::size_t i = 0; i < names.size(); ++i)
                if (names[i] == c) return static_cast<int>(i);
        return -1;
    };
    int ti = find(o.time_col, {"t_s", "time_s", "time (s)", "t (s)", "time [s]", "time", "t",
                               "seconds", "elapsed", "elapsed_s", "t_ms", "time_ms", "time (ms)",
                               "time [ms]", "time (min)", "t_min"});
    int mi = find(o.mass_col, {"mass_g", "mass (g)", "mass [g]", "weight_g", "weight (g)",
                               "weight [g]", "value", "mass", "weight", "reading", "m_g", "mass_kg",
                               "mass (kg)", "mass [kg]", "weight (kg)", "mass_mg", "mass (mg)"});
    if (ti < 0 || mi < 0)
        throw UsageError(fmt::format(
            "{}: cannot tell the time and mass columns apart in '{}': give --time-col and "
            "--mass-col",
            path, header));
    const std::string& tn = names[static_cast<std::size_t>(ti)];
    const double t_scale = tn.find("ms") != std::string::npos    ? 1e-3
                           : tn.find("min") != std::string::npos ? 60.0
                                                                 : 1.0;
    const std::string& mn = names[static_cast<std::size_t>(mi)];
    std::string unit = o.unit;
    if (unit.empty())
        unit = mn.find("kg") != std::string::npos   ? "kg"
               : mn.find("mg") != std::string::npos ? "mg"
                                                    : "g";
    if (!daq::ohaus::grams_per_unit(unit))
        throw UsageError(
            fmt::format("--unit must be a mass unit (g, kg, mg, lb, oz ...), not '{}'", unit));
    int ui = find("", {"unit"});
    int si = find("", {"stable"});
    int ri = find("", {"raw"});
    std::vector<Line> out;
    std::string row;
    int no = 1;
    double t0 = NAN, last = -INFINITY;
    while (std::getline(f, row)) {
        ++no;
        if (row.find_first_not_of(" \t\r") == std::string::npos) continue;
        auto v = split(row, sep);
        if (v.size() != cols.size())
            throw UsageError(fmt::format("{} line {}: {} fields where the header has {}", path, no,
                                         v.size(), cols.size()));
        auto t = number(v[static_cast<std::size_t>(ti)], decimal_comma);
        if (!t)
            throw UsageError(fmt::format("{} line {}: the time '{}' is not a number", path, no,
                                         v[static_cast<std::size_t>(ti)]));
        auto m = number(v[static_cast<std::size_t>(mi)], decimal_comma);
        if (!m)
            throw UsageError(fmt::format("{} line {}: the mass '{}' is not a number", path, no,
                                         v[static_cast<std::size_t>(mi)]));
        double ts = *t * t_scale;
        if (std::isnan(t0)) t0 = ts;
        if (!(ts > last))
            throw UsageError(fmt::format("{} line {}: the time does not increase", path, no));
        if (!std::isfinite(ts) || ts - t0 >= max_record_time_s)
            throw UsageError(
                fmt::format("{} line {}: the time {} s is more than {:g} s after the first row",
                            path, no, *t, max_record_time_s));
        last = ts;
        std::string u = ui >= 0 ? lower_trim(v[static_cast<std::size_t>(ui)]) : unit;
        if (ui >= 0 && !daq::ohaus::grams_per_unit(u))
            throw UsageError(
                fmt::format("{} line {}: the unit '{}' is not a mass unit", path, no, u));
        bool stable = true;
        if (si >= 0) {
            auto s = lower_trim(v[static_cast<std::size_t>(si)]);
            stable = !(s == "0" || s == "false" || s == "no" || s == "?");
        }
        if (ri >= 0) {
            auto raw = daq::ohaus::unescape_raw(v[static_cast<std::size_t>(ri)]);
            if (raw && daq::ohaus::parse_line(*raw).weight) {
                out.push_back({ts - t0, *raw});
                continue;
            }
        }
        // Enough decimals that the line parses back to the CSV's value.
        int decimals = u == "kg" ? 9 : u == "mg" ? 3 : 6;
        out.push_back({ts - t0, daq::ohaus::format_weight_line(*m, u, stable, decimals)});
    }
    if (out.empty()) throw UsageError(fmt::format("{}: no data rows", path));
    return out;
}

namespace {

struct ImportArgs {
    std::string file, db, format = "auto", grain, aperture, silo, operator_name, notes, time_col,
                          mass_col, unit;
    std::optional<double> fill_kg;
    std::string reparse_of;
    bool json = false;
};

// Writes the lines as one trial; on any failure the trial is removed again: never half done.
int write_trial(const ImportArgs& a, const std::vector<Line>& lines, std::uint64_t invalid,
                const std::string& source, std::optional<std::int64_t> parent,
                const std::string& how) {
    db::Database d(a.db, db::OpenMode::create, db::Durability::normal);
    db::TrialStart s;
    s.source = source;
    s.parent_trial_id = parent;
    s.fill_kg = a.fill_kg;
    s.operator_name = a.operator_name;
    s.notes = a.notes.empty() ? how : a.notes;
    s.command = command_line;
    s.settings_json = nlohmann::json{
        {"imported_from", std::filesystem::absolute(a.file).string()},
        {"format", how}}.dump();
    if (!a.grain.empty()) s.grain_id = db::find_grain(d, a.grain).id;
    if (!a.aperture.empty()) s.aperture_id = db::find_aperture(d, a.aperture).id;
    if (!a.silo.empty()) s.silo_id = db::find_silo(d, a.silo).id;
    if (a.fill_kg && !(*a.fill_kg > 0))
        throw UsageError(fmt::format("--fill-kg must be > 0, not {}", *a.fill_kg));
    std::int64_t id = 0;
    try {
        db::TrialWriter w(d, s, std::chrono::hours(24));  // one batch: committed at the end
        id = w.id();
        LineRecorder rec(w, db::unix_now_s(), "g");
        for (const auto& l : lines) rec.record(l.t_s, l.bytes, daq::ohaus::parse_line(l.bytes));
        rec.add_invalid(invalid);
        w.finish({"complete", how, rec.samples, rec.bad_lines});
        if (a.json)
            fmt::print("{}\n", nlohmann::json{{"trial_id", id},
                                              {"uid", w.uid()},
                                              {"samples", rec.samples},
                                              {"bad_lines", rec.bad_lines},
                                              {"source", source}}
                                   .dump(2));
        else
            fmt::print("trial {} ({}): {} samples, {} bad lines from {} ({})\n", id, w.uid(),
                       rec.samples, rec.bad_lines, a.file, how);
    } catch (...) {
        discard_trial(d, id);
        throw;
    }
    return exit_ok;
}

bool looks_like_capture(const std::string& path) {
    std::ifstream f(path);
    std::string first;
    return std::getline(f, first) && first.rfind("# siloflux capture", 0) == 0;
}

int run_import(const ImportArgs& a) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(a.file, ec))
        throw UsageError(fmt::format("no file {}", a.file));
    std::string format = a.format;
    if (format == "auto") format = looks_like_capture(a.file) ? "capture" : "csv";
    if (format != "capture" && format != "csv")
        throw UsageError(fmt::format("--format must be auto, capture or csv, not '{}'", a.format));
    // Everything is read and checked before the database is touched.
    std::uint64_t invalid = 0;
    auto lines = format == "capture" ? read_capture(a.file, invalid)
                                     : read_csv(a.file, {a.time_col, a.mass_col, a.unit});
    std::optional<std::int64_t> parent;
    if (!a.reparse_of.empty()) {
        db::Database d(a.db, db::OpenMode::existing);
        parent = db::find_trial(d, a.reparse_of).id;
    }
    return write_trial(a, lines, invalid, format == "capture" && parent ? "replay" : "import",
                       parent, format == "capture" ? "raw capture parsed again" : "CSV import");
}

// ---- replay ---------------------------------------------------------------------------------

struct ReplayArgs {
    std::string db, trial, symlink;
    double speed = 1.0;
    bool max = false, json = false, to_pty = false;
};

// A simulated balance on a pseudo-terminal that plays the recording when asked to print (CP),
// for a second siloflux or any serial tool.
int replay_to_pty(const ReplayArgs& a, const db::TrialSummary& t,
                  std::vector<std::pair<double, std::string>> lines) {
    if (a.max) throw UsageError("--max needs an in-process replay; give --speed with --to-pty");
    daq::SimulatedBalanceConfig cfg;
    cfg.noise_g = 0;
    daq::SimulatedBalance balance([](double) { return 0.0; }, cfg);
    balance.set_script(std::move(lines), a.speed);
    auto done_since = std::chrono::steady_clock::time_point::max();
    serve_simulated_balance(
        balance, a.symlink,
        [&](const std::string& path) {
            return fmt::format(
                "replaying trial {} on {} at {}x once a client starts continuous print (CP); "
                "Ctrl-C ends it",
                t.id, path, a.speed);
        },
        [&] {  // three seconds after the last line
            auto now = std::chrono::steady_clock::now();
            if (balance.script_done() && done_since == std::chrono::steady_clock::time_point::max())
                done_since = now;
            return done_since != std::chrono::steady_clock::time_point::max() &&
                   now - done_since > std::chrono::seconds(3);
        });
    return exit_ok;
}

int run_replay(const ReplayArgs& a) {
    if (!a.max && !(a.speed > 0 && a.speed <= 1000))
        throw UsageError(
            fmt::format("--speed must be greater than 0 and at most 1000, not {}", a.speed));
    db::Database d(a.db, db::OpenMode::existing);
    auto t = db::find_trial(d, a.trial);
    if (t.status == "recording")
        throw UsageError(fmt::format("trial {} is still being recorded", t.id));
    // The original lines in time order: samples and the other lines, as they arrived.
    std::vector<std::pair<double, std::string>> lines;
    {
        SQLite::Statement q(
            d.sql(),
            "SELECT t_s, raw, 0 AS k, seq FROM samples WHERE trial_id = ? UNION ALL "
            "SELECT t_s, raw, 1, rowid FROM raw_lines WHERE trial_id = ? ORDER BY 1, 3, 4");
        q.bind(1, t.id);
        q.bind(2, t.id);
        while (q.executeStep()) {
            auto raw = daq::ohaus::unescape_raw(q.getColumn(1).getString());
            if (!raw)
                throw std::runtime_error(
                    fmt::format("trial {}: a stored raw line is malformed", t.id));
            lines.push_back({q.getColumn(0).getDouble(), *raw});
        }
    }
    if (!a.max && !lines.empty() && !(lines.back().first / a.speed < max_record_time_s))
        throw UsageError(fmt::format(
            "replaying trial {} at {}x would take {:g} s: give a larger --speed or --max", t.id,
            a.speed, lines.back().first / a.speed));
    if (a.to_pty) return replay_to_pty(a, t, std::move(lines));
    db::recover_interrupted(d);
    db::TrialStart s;
    s.source = "replay";
    s.parent_trial_id = t.id;
    s.command = command_line;
    s.notes = fmt::format("replay of trial {} ({})", t.id, t.uid);
    {
        SQLite::Statement q(
            d.sql(),
            "SELECT grain_id, aperture_id, silo_id, balance_id, fill_kg, tare_g, drop_height_mm, "
            "coalesce(operator,''), settings_json FROM trials WHERE id = ?");
        q.bind(1, t.id);
        q.executeStep();
        auto opt_id = [&](int c) -> std::optional<std::int64_t> {
            if (q.getColumn(c).isNull()) return std::nullopt;
            return q.getColumn(c).getInt64();
        };
        auto opt_d = [&](int c) -> std::optional<double> {
            if (q.getColumn(c).isNull()) return std::nullopt;
            return q.getColumn(c).getDouble();
        };
        s.grain_id = opt_id(0), s.aperture_id = opt_id(1), s.silo_id = opt_id(2),
        s.balance_id = opt_id(3);
        s.fill_kg = opt_d(4), s.tare_g = opt_d(5), s.drop_height_mm = opt_d(6);
        s.operator_name = q.getColumn(7).getString();
        s.settings_json = q.getColumn(8).getString();
    }
    db::TrialWriter w(d, s);
    LineRecorder rec(w, db::unix_now_s(), "g");
    const auto start = std::chrono::steady_clock::now();
    for (const auto& [ts, bytes] : lines) {
        if (!a.max) {
            auto due = start + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                   std::chrono::duration<double>(ts / a.speed));
            std::this_thread::sleep_until(due);
            w.maybe_commit();
        }
        if (interrupted.load()) {
            w.finish({"aborted", "the operator pressed Ctrl-C", rec.samples, rec.bad_lines});
            return exit_failure;
        }
        rec.record(ts, bytes, daq::ohaus::parse_line(bytes));  // the original times, at any speed
    }
    w.finish({"complete", fmt::format("replay of trial {}", t.id), rec.samples, rec.bad_lines});
    if (a.json)
        fmt::print("{}\n", nlohmann::json{{"trial_id", w.id()},
                                          {"uid", w.uid()},
                                          {"replay_of", t.id},
                                          {"samples", rec.samples},
                                          {"bad_lines", rec.bad_lines}}
                               .dump(2));
    else
        fmt::print("trial {} ({}): replay of trial {}, {} samples\n", w.id(), w.uid(), t.id,
                   rec.samples);
    return exit_ok;
}

}  // namespace

void register_import_commands(CLI::App& app, Action& action) {
    auto add_import = [&](const char* name, const char* help, bool reparse) {
        auto a = std::make_shared<ImportArgs>();
        auto* c = app.add_subcommand(name, help);
        c->add_option("file", a->file,
                      reparse ? "a raw capture (acquire --capture)" : "a raw capture or a CSV file")
            ->required();
        add_db_option(c, a->db);
        if (reparse) {
            a->format = "capture";
            c->add_option("--trial", a->reparse_of,
                          "the trial the capture belongs to (the new one is linked to it)");
        } else {
            c->add_option("--format", a->format, "auto, capture or csv")->capture_default_str();
            c->add_option("--time-col", a->time_col,
                          "CSV: the time column (found by its name otherwise)");
            c->add_option("--mass-col", a->mass_col,
                          "CSV: the mass column (found by its name otherwise)");
            c->add_option("--unit", a->unit,
                          "CSV: the mass unit (from the header otherwise; default g)");
        }
        c->add_option("--grain", a->grain, "grain batch (catalog name)");
        c->add_option("--aperture", a->aperture, "aperture (catalog name or D in mm)");
        c->add_option("--silo", a->silo, "silo (catalog name)");
        c->add_option("--fill-kg", a->fill_kg, "mass filled into the silo, kg");
        c->add_option("--operator", a->operator_name, "who ran the trial");
        c->add_option("--notes", a->notes, "free notes");
        c->add_flag("--json", a->json, "print JSON");
        c->callback([a, &action] { action = [a] { return run_import(*a); }; });
    };
    add_import(
        "import",
        "store a raw capture or a CSV file (time and mass columns) as a trial, in one transaction",
        false);
    add_import("reparse", "parse a raw capture again into a new trial (after a parser improvement)",
               true);

    auto r = std::make_shared<ReplayArgs>();
    auto* c = app.add_subcommand(
        "replay", "re-emit a recorded trial's balance lines into a new trial (source replay)");
    add_db_option(c, r->db);
    c->add_option("--trial", r->trial, "trial id or uid")->required();
    c->add_option("--speed", r->speed, "N times faster than recorded")->capture_default_str();
    c->add_flag("--max", r->max, "as fast as possible");
    c->add_flag("--to-pty", r->to_pty,
                "play the recording as a simulated balance on a pseudo-terminal (prints its path)");
    c->add_option("--symlink", r->symlink, "with --to-pty: also make this symlink to the device");
    c->add_flag("--json", r->json, "print JSON");
    c->callback([r, &action] {
        action = [r] {
            install_signal_handlers();
            return run_replay(*r);
        };
    });
}

}  // namespace siloflux::app
