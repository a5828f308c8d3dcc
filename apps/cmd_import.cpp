// import (raw captures and CSV files), reparse, replay.
#include <fmt/format.h>
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <thread>

#include "apps/cli.hpp"
#include "daq/importers.hpp"
#include "daq/ohaus_balance.hpp"
#include "daq/pty.hpp"
#include "daq/simulated_balance.hpp"
#include "db/catalog.hpp"
#include "db/pictures.hpp"
#include "db/trials.hpp"
#include "pipeline/acquisition.hpp"
#include "pipeline/line_recorder.hpp"
#include "pipeline/trial_analysis.hpp"

namespace siloflux::app {

using daq::CsvOptions;
using daq::detect_format;
using daq::ImportedTrial;
using daq::ImportEvent;
using daq::ImportLine;
using daq::max_record_time_s;
using daq::read_capture;
using daq::read_csv;
using daq::read_json_export;

namespace {

struct ImportArgs {
    std::string file, db, format = "auto", grain, aperture, silo, operator_name, notes, time_col,
                          mass_col, unit;
    std::optional<double> fill_kg;
    std::string reparse_of;
    bool reparse = false, json = false;
};

// A reparse must parse the capture of the trial it names: the capture says which trial it
// recorded (acquire writes "E t trial UID"); an older capture is compared with the trial's
// first readings instead.
void check_capture_is_of(db::Database& d, const ImportedTrial& cap, const db::TrialSummary& t,
                         const std::string& path) {
    if (!cap.uid.empty()) {
        if (cap.uid != t.uid)
            throw UsageError(fmt::format("{} is the capture of trial {}, not of trial {} ({})",
                                         path, cap.uid, t.id, t.uid));
        return;
    }
    std::vector<std::string> raws = db::load_sample_raw(d, t.id, 20);
    std::size_t k = 0;
    for (const auto& l : cap.lines) {
        if (k >= raws.size()) break;
        if (daq::ohaus::parse_line(l.bytes).kind != daq::ohaus::LineKind::weight) continue;
        if (daq::ohaus::escape_raw(l.bytes) != raws[k])
            throw UsageError(fmt::format(
                "{} does not hold trial {}'s readings (reading {} is '{}', the trial's '{}'): "
                "give the trial it was captured with",
                path, t.id, k + 1, daq::ohaus::escape_raw(l.bytes), raws[k]));
        ++k;
    }
    if (k < raws.size())
        throw UsageError(fmt::format("{} has fewer readings than trial {} ({} of its first {})",
                                     path, t.id, k, raws.size()));
}

// The trials of one file, each written whole; on any failure every one written is removed
// again: never half done.
int write_trials(const ImportArgs& a, const std::vector<ImportedTrial>& trials,
                 std::optional<db::TrialSummary> reparse_of) {
    if (a.fill_kg && !(*a.fill_kg > 0))
        throw UsageError(fmt::format("--fill-kg must be > 0, not {}", *a.fill_kg));
    db::Database d(a.db, db::OpenMode::create, db::Durability::normal);
    // The catalog entries given, checked before anything is written.
    std::optional<std::int64_t> grain, aperture, silo;
    if (!a.grain.empty()) grain = db::find_grain(d, a.grain).id;
    if (!a.aperture.empty()) aperture = db::find_aperture(d, a.aperture).id;
    if (!a.silo.empty()) silo = db::find_silo(d, a.silo).id;
    std::vector<db::TrialStart> starts;
    for (const auto& it : trials) {
        db::TrialStart s;
        std::optional<std::int64_t> original;
        if (reparse_of) {
            check_capture_is_of(d, it, *reparse_of, a.file);
            s = db::load_trial_start(d, reparse_of->id);
            s.source = db::TrialSource::replay;
            s.copy_kind = db::CopyKind::reparse;
            s.copy_of_uid = reparse_of->discharge_uid();
            s.time_scale = reparse_of->time_scale.value_or(1.0);
            s.parent_trial_id = reparse_of->id;
            s.seed.reset();
        } else {
            s.source = db::TrialSource::import;
            if (!it.uid.empty()) {  // a siloflux export: a copy of the trial it exported
                s.copy_kind = db::CopyKind::import;
                s.copy_of_uid = it.copy_of_uid.empty() ? it.uid : it.copy_of_uid;
                s.time_scale = it.time_scale.value_or(1.0);
                original = db::trial_id_of_uid(d, it.uid);
                s.parent_trial_id = original;
            }
            if (original) {  // the exported trial is here: its catalog entries and fill
                const auto o = db::load_trial_start(d, *original);
                s.grain_id = o.grain_id, s.aperture_id = o.aperture_id, s.silo_id = o.silo_id;
                s.fill_kg = o.fill_kg;
            }
            // The export's own metadata, resolved in this database's catalog.
            if (!it.grain.empty() && !s.grain_id && !grain)
                s.grain_id = db::find_grain(d, it.grain).id;
            if (!it.aperture.empty() && !s.aperture_id && !aperture)
                s.aperture_id = db::find_aperture(d, it.aperture).id;
            if (!it.silo.empty() && !s.silo_id && !silo) s.silo_id = db::find_silo(d, it.silo).id;
            if (!s.fill_kg) s.fill_kg = it.fill_kg;
            s.operator_name = it.operator_name;
            s.notes = it.notes;
        }
        if (grain) s.grain_id = grain;
        if (aperture) s.aperture_id = aperture;
        if (silo) s.silo_id = silo;
        if (a.fill_kg) s.fill_kg = a.fill_kg;
        if (!a.operator_name.empty()) s.operator_name = a.operator_name;
        if (!a.notes.empty()) s.notes = a.notes;
        if (s.notes.empty()) s.notes = it.format;
        s.command = command_line;
        auto settings = nlohmann::json::parse(it.settings_json.empty() ? "{}" : it.settings_json,
                                              nullptr, false);
        if (!settings.is_object()) settings = nlohmann::json::object();
        settings["imported_from"] = std::filesystem::absolute(a.file).string();
        settings["format"] = it.format;
        s.settings_json = settings.dump();
        starts.push_back(std::move(s));
    }
    std::vector<std::int64_t> written;
    nlohmann::json out = nlohmann::json::array();
    try {
        for (std::size_t k = 0; k < trials.size(); ++k) {
            const auto& it = trials[k];
            db::TrialWriter w(d, starts[k], std::chrono::hours(24));  // one batch: at the end
            written.push_back(w.id());
            pipeline::LineRecorder rec(w, db::unix_now_s(), "g");
            for (const auto& l : it.lines)
                rec.record(l.t_s, l.bytes, daq::ohaus::parse_line(l.bytes));
            rec.add_invalid(it.invalid);
            for (const auto& e : it.events) w.add_event(e.t_s, e.kind, e.note);
            int copied = 0;
            if (reparse_of)  // the same discharge: its operator's marks and the rest
                copied = pipeline::copy_trial_events(db::load_events(d, reparse_of->id), w, 1.0);
            w.finish({db::TrialStatus::complete, it.format, rec.samples, rec.bad_lines});
            std::vector<db::TrialPicture> pictures;
            for (const auto& p : it.pictures)
                pictures.push_back({p.name, p.caption, p.t_s, p.bytes});
            if (!pictures.empty()) db::store_trial_pictures(d, w.id(), pictures);
            out.push_back({{"trial_id", w.id()},
                           {"uid", w.uid()},
                           {"samples", rec.samples},
                           {"bad_lines", rec.bad_lines},
                           {"events", static_cast<int>(it.events.size()) + copied},
                           {"pictures", pictures.size()},
                           {"source", starts[k].source},
                           {"copy_of_uid", starts[k].copy_of_uid},
                           {"format", it.format}});
        }
    } catch (...) {
        for (auto id : written) pipeline::discard_trial(d, id);
        throw;
    }
    if (a.json) {
        fmt::print("{}\n", (out.size() == 1 ? out[0] : out).dump(2));
    } else {
        for (const auto& t : out)
            fmt::print("trial {} ({}): {} samples, {} bad lines, {} events from {} ({}){}\n",
                       t["trial_id"].get<std::int64_t>(), t["uid"].get<std::string>(),
                       t["samples"].get<std::int64_t>(), t["bad_lines"].get<std::int64_t>(),
                       t["events"].get<int>(), a.file, t["format"].get<std::string>(),
                       t["copy_of_uid"].get<std::string>().empty()
                           ? ""
                           : fmt::format(", a copy of {}", t["copy_of_uid"].get<std::string>()));
    }
    return exit_ok;
}

int run_import(const ImportArgs& a) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(a.file, ec))
        throw UsageError(fmt::format("no file {}", a.file));
    std::string format = a.format == "auto" ? detect_format(a.file) : a.format;
    if (format != "capture" && format != "csv" && format != "json")
        throw UsageError(
            fmt::format("--format must be auto, capture, csv or json, not '{}'", a.format));
    // Everything is read and checked before the database is touched.
    std::vector<ImportedTrial> trials =
        format == "capture" ? std::vector<ImportedTrial>{read_capture(a.file)}
        : format == "json"  ? read_json_export(a.file)
                            : read_csv(a.file, {a.time_col, a.mass_col, a.unit});
    std::optional<db::TrialSummary> parent;
    if (a.reparse) {  // the trial it is the capture of: given, or named by the capture itself
        if (format != "capture")
            throw UsageError(fmt::format("reparse reads a raw capture; {} is {}", a.file, format));
        db::Database d(a.db, db::OpenMode::existing);
        if (!a.reparse_of.empty())
            parent = db::find_trial(d, a.reparse_of);
        else if (!trials[0].uid.empty())
            parent = db::find_trial(d, trials[0].uid);
        else
            throw UsageError(fmt::format(
                "{} does not say which trial it is the capture of (an older capture): give "
                "--trial",
                a.file));
    }
    return write_trials(a, trials, parent);
}

// ---- replay ---------------------------------------------------------------------------------

struct ReplayArgs {
    std::string db, trial, symlink;
    double speed = 1.0;
    bool max = false, json = false, to_pty = false, speed_given = false;
};

// A simulated balance on a pseudo-terminal that plays the recording when asked to print (CP),
// for a second siloflux or any serial tool.
int replay_to_pty(const ReplayArgs& a, const db::TrialSummary& t,
                  std::vector<std::pair<double, std::string>> lines) {
    if (a.max) throw UsageError("--max needs an in-process replay; give --speed with --to-pty");
    daq::SimulatedBalanceConfig cfg;
    cfg.noise_g = 0;
    daq::SimulatedBalance balance([](double) { return 0.0; }, cfg);
    balance.set_script(std::move(lines), a.speed, t.discharge_uid());
    auto done_since = std::chrono::steady_clock::time_point::max();
    pipeline::serve_simulated_balance(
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
        },
        interrupted);
    return exit_ok;
}

int run_replay(const ReplayArgs& a) {
    if (!a.max && !(a.speed > 0 && a.speed <= 1000))
        throw UsageError(
            fmt::format("--speed must be greater than 0 and at most 1000, not {}", a.speed));
    if (a.max && a.speed_given) throw UsageError("give --speed or --max, not both");
    if (!a.symlink.empty() && !a.to_pty)
        throw UsageError("--symlink names the pseudo-terminal of --to-pty: give --to-pty too");
    // Played to a pseudo-terminal, the trial is only read; replayed in-process, a copy is written.
    auto d = a.to_pty ? open_for_reading(a.db) : db::Database(a.db, db::OpenMode::existing);
    auto t = db::find_trial(d, a.trial);
    if (t.status == "recording")
        throw UsageError(fmt::format("trial {} is still being recorded", t.id));
    // The original lines in time order: samples and the other lines, as they arrived.
    std::vector<std::pair<double, std::string>> lines;
    for (auto& [ts, escaped] : db::load_trial_lines(d, t.id)) {
        auto raw = daq::ohaus::unescape_raw(escaped);
        if (!raw)
            throw std::runtime_error(fmt::format("trial {}: a stored raw line is malformed", t.id));
        lines.emplace_back(ts, *raw);
    }
    if (!a.max && !lines.empty() && !(lines.back().first / a.speed < max_record_time_s))
        throw UsageError(fmt::format(
            "replaying trial {} at {}x would take {:g} s: give a larger --speed or --max", t.id,
            a.speed, lines.back().first / a.speed));
    if (a.to_pty) return replay_to_pty(a, t, std::move(lines));

    // The original's start document, as a copy of it: the same catalog entries, fill and
    // settings, on the original's clock (the lines keep their times at any speed).
    db::TrialStart s = db::load_trial_start(d, t.id);
    s.source = db::TrialSource::replay;
    s.parent_trial_id = t.id;
    s.copy_kind = db::CopyKind::replay;
    s.copy_of_uid = t.discharge_uid();
    s.time_scale = t.time_scale.value_or(1.0);
    s.command = command_line;
    s.notes = fmt::format("replay of trial {} ({})", t.id, t.uid);
    s.seed.reset();
    db::TrialWriter w(d, s);
    pipeline::copy_trial_events(db::load_events(d, t.id), w, 1.0);
    pipeline::LineRecorder rec(w, db::unix_now_s(), "g");
    const auto start = std::chrono::steady_clock::now();
    for (const auto& [ts, bytes] : lines) {
        if (!a.max) {
            auto due = start + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                   std::chrono::duration<double>(ts / a.speed));
            std::this_thread::sleep_until(due);
            w.maybe_commit();
        }
        if (interrupted.load()) {
            w.finish({db::TrialStatus::aborted, interrupt_reason(), rec.samples, rec.bad_lines});
            return exit_failure;
        }
        rec.record(ts, bytes, daq::ohaus::parse_line(bytes));  // the original times, at any speed
    }
    w.finish({db::TrialStatus::complete, fmt::format("replay of trial {}", t.id), rec.samples,
              rec.bad_lines});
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
            a->reparse = true;
            c->add_option("--trial", a->reparse_of,
                          "the trial the capture belongs to (default: the one the capture names); "
                          "the new trial is linked to it and takes its grain, aperture and silo");
        } else {
            c->add_option("--format", a->format,
                          "auto, capture, csv or json (siloflux's JSON export)")
                ->capture_default_str();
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
        "store a raw capture, a CSV file (time and mass columns; siloflux's export: each of its "
        "trials) or siloflux's JSON export as trials, in one go",
        false);
    add_import("reparse", "parse a raw capture again into a new trial (after a parser improvement)",
               true);

    auto r = std::make_shared<ReplayArgs>();
    auto* c = app.add_subcommand(
        "replay", "re-emit a recorded trial's balance lines into a new trial (source replay)");
    add_db_option(c, r->db);
    c->add_option("--trial", r->trial, "trial id or uid")->required();
    auto* speed = c->add_option("--speed", r->speed,
                                "N times faster than recorded (a copy recorded from --to-pty "
                                "keeps the speed: a campaign never mixes it with real-time trials)")
                      ->capture_default_str();
    c->add_flag("--max", r->max, "as fast as possible");
    c->add_flag("--to-pty", r->to_pty,
                "play the recording as a simulated balance on a pseudo-terminal (prints its path)");
    c->add_option("--symlink", r->symlink, "with --to-pty: also make this symlink to the device");
    c->add_flag("--json", r->json, "print JSON");
    c->callback([r, speed, &action] {
        r->speed_given = speed->count() > 0;
        action = [r] {
            install_signal_handlers();
            return run_replay(*r);
        };
    });
}

}  // namespace siloflux::app
