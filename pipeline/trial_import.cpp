#include "pipeline/trial_import.hpp"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <thread>

#include "daq/digest.hpp"
#include "daq/ohaus_protocol.hpp"
#include "daq/simulated_balance.hpp"
#include "db/analyses.hpp"
#include "db/catalog.hpp"
#include "db/pictures.hpp"
#include "pipeline/errors.hpp"
#include "pipeline/line_recorder.hpp"
#include "pipeline/open_for_reading.hpp"
#include "pipeline/trial_analysis.hpp"
#include "pipeline/trial_copy.hpp"

namespace siloflux::pipeline {

namespace {

using nlohmann::json;

// A reparse must parse the capture of the trial it names: the capture says which trial it
// recorded (acquire writes "E t trial UID"); an older capture is compared with the trial's
// first readings instead.
void check_capture_is_of(db::Database& d, const daq::ImportedTrial& cap, const db::TrialSummary& t,
                         const std::string& path) {
    if (!cap.uid.empty()) {
        if (cap.uid != t.uid)
            throw BadInput(fmt::format("{} is the capture of trial {}, not of trial {} ({})", path,
                                       cap.uid, t.id, t.uid));
        return;
    }
    std::vector<std::string> raws = db::load_sample_raw(d, t.id, 20);
    std::size_t k = 0;
    for (const auto& l : cap.lines) {
        if (k >= raws.size()) break;
        if (daq::ohaus::parse_line(l.bytes).kind != daq::ohaus::LineKind::weight) continue;
        if (daq::ohaus::escape_raw(l.bytes) != raws[k])
            throw BadInput(fmt::format(
                "{} does not hold trial {}'s readings (reading {} is '{}', the trial's '{}'): "
                "give the trial it was captured with",
                path, t.id, k + 1, daq::ohaus::escape_raw(l.bytes), raws[k]));
        ++k;
    }
    if (k < raws.size())
        throw BadInput(fmt::format("{} has fewer readings than trial {} ({} of its first {})", path,
                                   t.id, k, raws.size()));
}

// The documents of a format-2 export, each field checked and named when it is not what the
// export writes.
class Documents {
  public:
    Documents(const std::string& text, std::string where)
        : j_(json::parse(text, nullptr, false)), where_(std::move(where)) {
        if (!j_.is_object()) fail("documents", "not an object");
    }
    const json& part(const char* key) const {
        if (!j_.contains(key)) fail(key, "missing");
        return j_[key];
    }
    std::string text(const json& o, const char* key, const char* doc) const {
        if (!o.is_object() || !o.contains(key)) fail(doc, fmt::format("no {}", key));
        if (o[key].is_null()) return {};
        if (!o[key].is_string()) fail(doc, fmt::format("its {} is not text", key));
        return o[key].get<std::string>();
    }
    std::optional<double> number(const json& o, const char* key, const char* doc) const {
        if (!o.is_object() || !o.contains(key)) fail(doc, fmt::format("no {}", key));
        if (o[key].is_null()) return std::nullopt;
        if (!o[key].is_number()) fail(doc, fmt::format("its {} is not a number", key));
        return o[key].get<double>();
    }
    std::optional<std::int64_t> integer(const json& o, const char* key, const char* doc) const {
        if (!o.is_object() || !o.contains(key)) fail(doc, fmt::format("no {}", key));
        if (o[key].is_null()) return std::nullopt;
        if (!o[key].is_number_integer()) fail(doc, fmt::format("its {} is not an integer", key));
        return o[key].get<std::int64_t>();
    }
    [[noreturn]] void fail(const std::string& doc, const std::string& what) const {
        throw BadInput(fmt::format("{}: the {} document: {}", where_, doc, what));
    }

  private:
    json j_;
    std::string where_;
};

// What the import writes of one trial, all read and checked before the database is touched.
struct Plan {
    db::TrialStart start;
    std::optional<db::TrialStop> stop;  // a whole copy's: the original's stop
    std::optional<db::TrialExclusion> exclusion;
    std::vector<db::EventRecord> events;
    std::vector<db::RawLineRecord> raw_lines;
    std::vector<db::AnalysisRecord> analyses;
    std::optional<db::TrialBalance> balance;
    bool whole = false;
};

// A format-2 export's documents into the plan of its copy.
void read_documents(db::Database& d, const daq::ImportedTrial& it, const std::string& where,
                    Plan& p) {
    Documents doc(it.documents_json, where);
    const json& st = doc.part("start");
    auto& s = p.start;
    const std::string source = doc.text(st, "source", "start");
    if (auto src = db::parse_source(source))
        s.source = *src;
    else
        doc.fail("start",
                 fmt::format("the source '{}' is not one of {}", source, db::source_names()));
    s.created_utc = doc.text(st, "created_utc", "start");
    s.recorded_version = doc.text(st, "siloflux_version", "start");
    if (s.created_utc.empty() || s.recorded_version.empty())
        doc.fail("start", "it needs created_utc and siloflux_version");
    if (auto g = doc.text(st, "grain", "start"); !g.empty()) s.grain_id = db::find_grain(d, g).id;
    if (auto a = doc.text(st, "aperture", "start"); !a.empty())
        s.aperture_id = db::find_aperture(d, a).id;
    if (auto si = doc.text(st, "silo", "start"); !si.empty()) s.silo_id = db::find_silo(d, si).id;
    s.fill_kg = doc.number(st, "fill_kg", "start");
    s.tare_g = doc.number(st, "tare_g", "start");
    s.drop_height_mm = doc.number(st, "drop_height_mm", "start");
    s.temperature_c = doc.number(st, "temperature_c", "start");
    s.humidity_pct = doc.number(st, "humidity_pct", "start");
    s.operator_name = doc.text(st, "operator", "start");
    s.notes = doc.text(st, "notes", "start");
    s.command = doc.text(st, "command", "start");
    s.settings_json = doc.text(st, "settings_json", "start");
    s.scenario_json = doc.text(st, "scenario_json", "start");
    s.seed = doc.integer(st, "seed", "start");
    if (st.contains("balance") && !st["balance"].is_null()) {
        const json& b = st["balance"];
        p.balance = db::TrialBalance{
            doc.text(b, "model", "balance"), doc.text(b, "serial", "balance"),
            doc.number(b, "capacity_g", "balance"), doc.number(b, "readability_g", "balance")};
    }
    // The copy's own fields: a copy of the exported trial, of the discharge that one records.
    std::optional<double> scale = doc.number(st, "time_scale", "start");
    mark_copy(d, s, db::CopyKind::import, {it.uid, doc.text(st, "copy_of_uid", "start"), scale});

    const json& stop = doc.part("stop");
    if (stop.is_null())
        throw BadInput(fmt::format(
            "{}: trial {} was still being recorded when it was exported (it has no stop): "
            "export it again once it has ended",
            where, it.uid));
    const std::string status = doc.text(stop, "status", "stop");
    auto parsed = db::parse_status(status);
    if (!parsed || *parsed == db::TrialStatus::recording)
        doc.fail("stop",
                 fmt::format("the status '{}' is not one of {}", status, db::status_names()));
    p.stop = db::TrialStop{*parsed, doc.text(stop, "reason", "stop"),
                           doc.integer(stop, "sample_count", "stop").value_or(0),
                           doc.integer(stop, "bad_line_count", "stop").value_or(0),
                           doc.text(stop, "stopped_utc", "stop")};
    const json& ex = doc.part("exclusion");
    if (!ex.is_null())
        p.exclusion = db::TrialExclusion{doc.text(ex, "reason", "exclusion"),
                                         doc.text(ex, "created_utc", "exclusion")};
    for (const auto& e : doc.part("events")) {
        db::EventRecord r;
        r.t_s = doc.number(e, "t_s", "events");
        r.kind = doc.text(e, "kind", "events");
        r.note = doc.text(e, "note", "events");
        r.created_utc = doc.text(e, "created_utc", "events");
        if (r.kind.empty()) doc.fail("events", "an event without its kind");
        p.events.push_back(std::move(r));
    }
    for (const auto& r : doc.part("raw_lines")) {
        db::RawLineRecord l;
        l.t_s = doc.number(r, "t_s", "raw_lines").value_or(0);
        l.kind = doc.text(r, "kind", "raw_lines");
        l.raw = doc.text(r, "raw", "raw_lines");
        p.raw_lines.push_back(std::move(l));
    }
    for (const auto& a : doc.part("analyses")) {
        db::AnalysisRecord r;
        r.method = doc.text(a, "method", "analyses");
        r.version = doc.text(a, "version", "analyses");
        r.params_json = doc.text(a, "params_json", "analyses");
        r.results_json = doc.text(a, "results_json", "analyses");
        r.created_utc = doc.text(a, "created_utc", "analyses");
        p.analyses.push_back(std::move(r));
    }
    p.whole = true;
}

// Older exports and other loggers' files: the readings parsed again, the metadata the file has.
void read_metadata(db::Database& d, const daq::ImportedTrial& it, Plan& p) {
    auto& s = p.start;
    s.source = db::TrialSource::import;
    if (!it.uid.empty()) {  // a siloflux export or capture: a copy of the trial it holds
        mark_copy(d, s, db::CopyKind::import, {it.uid, it.copy_of_uid, it.time_scale});
    }
    // The file's own metadata, resolved in this database's catalog.
    if (!it.grain.empty() && !s.grain_id) s.grain_id = db::find_grain(d, it.grain).id;
    if (!it.aperture.empty() && !s.aperture_id)
        s.aperture_id = db::find_aperture(d, it.aperture).id;
    if (!it.silo.empty() && !s.silo_id) s.silo_id = db::find_silo(d, it.silo).id;
    if (!s.fill_kg) s.fill_kg = it.fill_kg;
    s.operator_name = it.operator_name;
    s.notes = it.notes;
}

ImportResult write_trial(db::Database& d, const daq::ImportedTrial& it, const Plan& p,
                         const std::optional<db::TrialSummary>& reparse_of) {
    db::TrialStart s = p.start;
    if (p.balance)
        s.balance_id = db::ensure_balance(d, p.balance->model, p.balance->serial,
                                          p.balance->capacity_g, p.balance->readability_g);
    db::TrialWriter w(d, s, std::chrono::hours(24));  // one batch: at the end
    ImportResult r;
    r.trial_id = w.id();
    r.uid = w.uid();
    r.format = it.format;
    r.source = s.source;
    r.copy_of_uid = s.copy_of_uid;
    r.whole = p.whole;
    try {
        if (p.whole) {  // the documents as they were
            for (const auto& x : it.stored)
                w.add_sample({x.seq, x.t_s, x.wall_unix_s, x.value, x.unit, x.stable, x.raw});
            for (const auto& l : p.raw_lines) w.add_raw_line(l.t_s, l.kind, l.raw);
            for (const auto& e : p.events) w.restore_event(e);
            r.samples = static_cast<std::int64_t>(it.stored.size());
            r.bad_lines = p.stop->bad_line_count;
            r.events = static_cast<int>(p.events.size());
            w.finish(*p.stop);
            r.status = p.stop->status;
        } else {
            LineRecorder rec(w, db::unix_now_s(), "g");
            for (const auto& l : it.lines)
                rec.record(l.t_s, l.bytes, daq::ohaus::parse_line(l.bytes));
            rec.add_invalid(it.invalid);
            for (const auto& e : it.events) w.add_event(e.t_s, e.kind, e.note);
            int copied = 0;
            if (reparse_of)  // the same discharge: its operator's marks and the rest
                copied = copy_trial_events(db::load_events(d, reparse_of->id), w, 1.0);
            w.finish({db::TrialStatus::complete, it.format, rec.samples, rec.bad_lines});
            r.samples = rec.samples;
            r.bad_lines = rec.bad_lines;
            r.events = static_cast<int>(it.events.size()) + copied;
            r.status = db::TrialStatus::complete;
        }
        if (p.exclusion)
            db::exclude_trial(d, w.id(), p.exclusion->reason, p.exclusion->created_utc);
        for (auto a : p.analyses) {
            a.scope = db::AnalysisScope::trial;
            a.trial_id = w.id();
            db::store_analysis_record(d, a);
        }
        r.analyses = p.analyses.size();
        std::vector<db::TrialPicture> pictures;
        for (const auto& pic : it.pictures)
            pictures.push_back({pic.name, pic.caption, pic.t_s, pic.bytes, 0, 0, pic.created_utc});
        if (!pictures.empty()) db::store_trial_pictures(d, w.id(), pictures);
        r.pictures = pictures.size();
    } catch (...) {
        discard_trial(d, w.id());
        throw;
    }
    return r;
}

}  // namespace

std::vector<ImportResult> import_file(const ImportOptions& o) {
    std::error_code ec;
    if (std::filesystem::is_directory(o.file, ec))
        throw BadInput(fmt::format(
            "{} is a folder; import reads one file (a capture, a CSV or a JSON export)", o.file));
    if (!std::filesystem::exists(o.file, ec)) throw BadInput(fmt::format("no file {}", o.file));
    if (!std::filesystem::is_regular_file(o.file, ec))
        throw BadInput(fmt::format("{} is not a regular file", o.file));
    const std::string format = o.format == "auto" ? daq::detect_format(o.file) : o.format;
    if (format != "capture" && format != "csv" && format != "json")
        throw BadInput(
            fmt::format("--format must be auto, capture, csv or json, not '{}'", o.format));
    if (o.reparse && format != "capture")
        throw BadInput(fmt::format("reparse reads a raw capture; {} is {}", o.file, format));
    if (o.fill_kg && !(*o.fill_kg > 0))
        throw BadInput(fmt::format("--fill-kg must be > 0, not {}", *o.fill_kg));
    // Everything is read and checked before the database is touched.
    const std::vector<daq::ImportedTrial> trials =
        format == "capture" ? std::vector<daq::ImportedTrial>{daq::read_capture(o.file)}
        : format == "json"  ? daq::read_json_export(o.file)
                            : daq::read_csv(o.file, o.csv);
    // (A reparse parses a capture again on purpose: it is never refused as imported before.)
    const std::string digest = o.reparse ? std::string() : daq::sha256_of_files({o.file});
    std::optional<db::TrialSummary> reparse_of;
    if (o.reparse) {  // the trial it is the capture of: given, or named by the capture itself
        db::Database d(o.db_path, db::OpenMode::existing);
        if (!o.reparse_of.empty())
            reparse_of = db::find_trial(d, o.reparse_of);
        else if (!trials[0].uid.empty())
            reparse_of = db::find_trial(d, trials[0].uid);
        else
            throw BadInput(fmt::format(
                "{} does not say which trial it is the capture of (an older capture): give "
                "--trial",
                o.file));
    }
    db::Database d(o.db_path, db::OpenMode::create, db::Durability::normal);
    // The same bytes once: a second import says where they went.
    std::vector<std::int64_t> earlier;
    if (!o.reparse) {
        earlier = db::trials_with_digest(d, digest);
        if (!earlier.empty() && !o.again) {
            std::string ids;
            for (auto id : earlier) ids += (ids.empty() ? "" : ", ") + std::to_string(id);
            throw BadInput(fmt::format(
                "{} is already imported as trial{} {} (the same bytes, SHA-256 {}...): nothing "
                "added; --again stores it again, marked as a copy",
                o.file, earlier.size() == 1 ? "" : "s", ids, digest.substr(0, 12)));
        }
    }
    // The catalog entries given, checked before anything is written.
    std::optional<std::int64_t> grain, aperture, silo;
    if (!o.grain.empty()) grain = db::find_grain(d, o.grain).id;
    if (!o.aperture.empty()) aperture = db::find_aperture(d, o.aperture).id;
    if (!o.silo.empty()) silo = db::find_silo(d, o.silo).id;
    std::vector<Plan> plans;
    for (std::size_t k = 0; k < trials.size(); ++k) {
        const auto& it = trials[k];
        const std::string where =
            trials.size() == 1 ? o.file
                               : fmt::format("{}: trial {} of {}", o.file, k + 1, trials.size());
        Plan p;
        auto& s = p.start;
        if (reparse_of) {
            check_capture_is_of(d, it, *reparse_of, o.file);
            s = db::load_trial_start(d, reparse_of->id);
            s.source = db::TrialSource::replay;
            mark_copy(d, s, db::CopyKind::reparse,
                      {reparse_of->uid, reparse_of->copy_of_uid, reparse_of->time_scale});
            s.seed.reset();
        } else if (!it.documents_json.empty()) {
            read_documents(d, it, where, p);
        } else {
            read_metadata(d, it, p);
        }
        if (!reparse_of && o.again && k < earlier.size() && !s.copy_kind) {
            // Other loggers' bytes stored again: a copy of the trial they gave first.
            const auto first = db::find_trial(d, std::to_string(earlier[k]));
            mark_copy(d, s, db::CopyKind::import, {first.uid, first.copy_of_uid, first.time_scale});
        }
        if (grain) s.grain_id = grain;
        if (aperture) s.aperture_id = aperture;
        if (silo) s.silo_id = silo;
        if (o.fill_kg) s.fill_kg = o.fill_kg;
        if (!o.operator_name.empty()) s.operator_name = o.operator_name;
        if (!o.notes.empty()) s.notes = o.notes;
        if (!p.whole) {
            if (s.notes.empty()) s.notes = it.format;
            s.command = o.command;
            auto settings =
                json::parse(it.settings_json.empty() ? "{}" : it.settings_json, nullptr, false);
            if (!settings.is_object()) settings = json::object();
            settings["imported_from"] = std::filesystem::absolute(o.file).string();
            settings["format"] = it.format;
            s.settings_json = settings.dump();
        }
        if (!o.reparse) s.source_digest = digest;
        s.copy_json = json{{"file", std::filesystem::absolute(o.file).string()},
                           {"format", it.format},
                           {"command", o.command},
                           {"copied_utc", db::utc_now_iso()}}
                          .dump();
        plans.push_back(std::move(p));
    }
    std::vector<ImportResult> out;
    try {
        for (std::size_t k = 0; k < trials.size(); ++k)
            out.push_back(write_trial(d, trials[k], plans[k], reparse_of));
    } catch (...) {
        for (const auto& r : out) discard_trial(d, r.trial_id);
        throw;
    }
    return out;
}

// ---- replay ---------------------------------------------------------------------------------

namespace {

// The trial to replay and its original lines in time order: samples and the other lines, as
// they arrived.
struct Recording {
    db::TrialSummary trial;
    std::vector<std::pair<double, std::string>> lines;
};

Recording load_recording(db::Database& d, const ReplayOptions& o) {
    if (!o.max && !(o.speed > 0 && o.speed <= 1000))
        throw BadInput(
            fmt::format("--speed must be greater than 0 and at most 1000, not {}", o.speed));
    Recording r{db::find_trial(d, o.trial), {}};
    if (r.trial.status == db::TrialStatus::recording)
        throw BadInput(fmt::format("trial {} is still being recorded", r.trial.id));
    for (auto& [ts, escaped] : db::load_trial_lines(d, r.trial.id)) {
        auto raw = daq::ohaus::unescape_raw(escaped);
        if (!raw)
            throw std::runtime_error(
                fmt::format("trial {}: a stored raw line is malformed", r.trial.id));
        r.lines.emplace_back(ts, *raw);
    }
    if (!o.max && !r.lines.empty() && !(r.lines.back().first / o.speed < daq::max_record_time_s))
        throw BadInput(fmt::format(
            "replaying trial {} at {}x would take {:g} s: give a larger --speed or --max",
            r.trial.id, o.speed, r.lines.back().first / o.speed));
    return r;
}

}  // namespace

ReplayResult replay_in_process(const ReplayOptions& o, const std::atomic<bool>& interrupt,
                               const InterruptReason& why) {
    db::Database d(o.db_path, db::OpenMode::existing);
    const auto rec_in = load_recording(d, o);
    const auto& t = rec_in.trial;
    // The original's start document, as a copy of it: the same catalog entries, fill, notes and
    // settings, on the original's clock (the lines keep their times at any speed).
    db::TrialStart s = db::load_trial_start(d, t.id);
    s.source = db::TrialSource::replay;
    // The times stored are the original's at any speed, so the copy's clock is the original's
    // (time_scale as the original's); the pace it was played at is kept in its settings.
    mark_copy(d, s, db::CopyKind::replay, {t.uid, t.copy_of_uid, t.time_scale});
    {
        auto settings =
            json::parse(s.settings_json.empty() ? "{}" : s.settings_json, nullptr, false);
        if (!settings.is_object()) settings = json::object();
        settings["replay_speed"] = o.max ? json("max") : json(o.speed);
        s.settings_json = settings.dump();
    }
    s.command = o.command;
    s.seed.reset();
    db::TrialWriter w(d, s);
    copy_trial_events(db::load_events(d, t.id), w, 1.0);
    LineRecorder rec(w, db::unix_now_s(), "g");
    ReplayResult r;
    r.trial_id = w.id();
    r.uid = w.uid();
    r.replay_of = t.id;
    const auto start = std::chrono::steady_clock::now();
    for (const auto& [ts, bytes] : rec_in.lines) {
        if (!o.max) {
            auto due = start + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                   std::chrono::duration<double>(ts / o.speed));
            std::this_thread::sleep_until(due);
            w.maybe_commit();
        }
        if (interrupt.load()) {
            w.finish({db::TrialStatus::aborted, why(), rec.samples, rec.bad_lines});
            r.samples = rec.samples, r.bad_lines = rec.bad_lines;
            return r;
        }
        rec.record(ts, bytes, daq::ohaus::parse_line(bytes));  // the original times, at any speed
    }
    w.finish({db::TrialStatus::complete, fmt::format("replay of trial {}", t.id), rec.samples,
              rec.bad_lines});
    r.samples = rec.samples, r.bad_lines = rec.bad_lines;
    r.complete = true;
    return r;
}

void replay_to_pty(const ReplayOptions& o, const std::string& symlink,
                   const std::atomic<bool>& interrupt) {
    if (o.max) throw BadInput("--max needs an in-process replay; give --speed with --to-pty");
    auto d = open_for_reading(o.db_path);
    auto rec = load_recording(d, o);
    daq::SimulatedBalanceConfig cfg;
    cfg.noise_g = 0;
    daq::SimulatedBalance balance([](double) { return 0.0; }, cfg);
    balance.set_script(std::move(rec.lines), o.speed, rec.trial.discharge_uid());
    bool told = false;
    serve_simulated_balance(
        balance, symlink,
        [&](const std::string& path) {
            return fmt::format(
                "replaying trial {} on {} at {}x once a client starts continuous print (CP); "
                "Ctrl-C ends it",
                rec.trial.id, path, o.speed);
        },
        [&] {  // the device stays open (and silent) after the last line, until Ctrl-C
            if (!told && balance.script_done()) {
                fmt::print(stderr,
                           "trial {} is replayed to its last line; the device stays open, "
                           "printing nothing, until Ctrl-C\n",
                           rec.trial.id);
                told = true;
            }
            return false;
        },
        interrupt);
}

}  // namespace siloflux::pipeline
