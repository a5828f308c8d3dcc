#include "pipeline/trial_export.hpp"

#include <fmt/format.h>

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "daq/base64.hpp"
#include "daq/ohaus_protocol.hpp"
#include "db/analyses.hpp"
#include "db/pictures.hpp"
#include "pipeline/errors.hpp"
#include "pipeline/trial_json.hpp"

namespace siloflux::pipeline {

namespace {

nlohmann::json text_or_null(const std::string& s) {
    return s.empty() ? nlohmann::json(nullptr) : nlohmann::json(s);
}

nlohmann::json id_or_null(const std::optional<std::int64_t>& v) {
    return v ? nlohmann::json(*v) : nlohmann::json(nullptr);
}

// CSV quoting for a field that may hold a comma, quote or line break.
std::string csv_field(const std::string& s) {
    if (s.find_first_of(",\"\r\n") == std::string::npos) return s;
    std::string q = "\"";
    for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
    return q + "\"";
}

nlohmann::json pictures_json(db::Database& d, std::int64_t trial_id) {
    nlohmann::json out = nlohmann::json::array();
    for (const auto& p : db::list_trial_pictures(d, trial_id))
        out.push_back(
            {{"name", p.name},
             {"caption", p.caption},
             {"t_s", opt_json(p.t_s)},
             {"width_px", p.width_px},
             {"height_px", p.height_px},
             {"created_utc", p.created_utc},
             // The bytes too: they cannot be made again from the samples.
             {"png_base64", daq::base64_encode(db::load_trial_picture(d, trial_id, p.name)->png)}});
    return out;
}

}  // namespace

nlohmann::json trial_documents_json(db::Database& d, std::int64_t trial_id) {
    const auto docs = db::load_trial_documents(d, trial_id);
    const auto t = db::find_trial(d, std::to_string(trial_id));
    const auto& s = docs.start;
    nlohmann::json start = {
        {"uid", docs.uid},
        {"created_utc", s.created_utc},
        {"siloflux_version", s.recorded_version},
        {"source", db::to_string(s.source)},
        {"grain", text_or_null(t.grain)},
        {"aperture", text_or_null(t.aperture)},
        {"silo", text_or_null(t.silo)},
        {"fill_kg", opt_json(s.fill_kg)},
        {"tare_g", opt_json(s.tare_g)},
        {"drop_height_mm", opt_json(s.drop_height_mm)},
        {"temperature_c", opt_json(s.temperature_c)},
        {"humidity_pct", opt_json(s.humidity_pct)},
        {"operator", s.operator_name},
        {"notes", s.notes},
        {"command", s.command},
        {"settings_json", s.settings_json},
        {"scenario_json", s.scenario_json},
        {"seed", id_or_null(s.seed)},
        {"copy_kind", s.copy_kind ? nlohmann::json(db::to_string(*s.copy_kind)) : nullptr},
        {"copy_of_uid", text_or_null(s.copy_of_uid)},
        {"time_scale", opt_json(s.time_scale)},
        {"source_digest", text_or_null(s.source_digest)},
        {"balance", nullptr}};
    if (docs.balance)
        start["balance"] = {{"model", docs.balance->model},
                            {"serial", docs.balance->serial},
                            {"capacity_g", opt_json(docs.balance->capacity_g)},
                            {"readability_g", opt_json(docs.balance->readability_g)}};
    nlohmann::json events = nlohmann::json::array(), raws = nlohmann::json::array(),
                   analyses = nlohmann::json::array();
    for (const auto& e : db::load_events(d, trial_id))
        events.push_back({{"t_s", opt_json(e.t_s)},
                          {"kind", e.kind},
                          {"note", e.note},
                          {"created_utc", e.created_utc}});
    for (const auto& r : db::load_raw_lines(d, trial_id))
        raws.push_back({{"t_s", r.t_s}, {"kind", r.kind}, {"raw", r.raw}});
    for (const auto& a : db::trial_analysis_records(d, trial_id))
        analyses.push_back({{"method", a.method},
                            {"version", a.version},
                            {"params_json", a.params_json},
                            {"results_json", a.results_json},
                            {"created_utc", a.created_utc}});
    nlohmann::json stop = nullptr, exclusion = nullptr;
    if (docs.stop)
        stop = {{"status", db::to_string(docs.stop->status)},
                {"reason", docs.stop->reason},
                {"sample_count", docs.stop->sample_count},
                {"bad_line_count", docs.stop->bad_line_count},
                {"stopped_utc", docs.stop->stopped_utc}};
    if (docs.exclusion)
        exclusion = {{"reason", docs.exclusion->reason},
                     {"created_utc", docs.exclusion->created_utc}};
    return {{"start", start}, {"events", events},       {"raw_lines", raws},
            {"stop", stop},   {"exclusion", exclusion}, {"analyses", analyses}};
}

std::string export_trials(db::Database& d, const std::vector<db::TrialSummary>& trials,
                          ExportFormat format, bool as_array) {
    for (const auto& t : trials)
        if (t.status == db::TrialStatus::recording)
            throw BadInput(fmt::format(
                "trial {} is still being recorded: export it once it has ended (its stop is "
                "not written yet)",
                t.id));
    std::string text;
    nlohmann::json docs = nlohmann::json::array();
    // The CSV: one row per sample and one per event (its kind in `event`), times to the last
    // digit (a round trip through `import` gives them back exactly), and a document row.
    if (format == ExportFormat::csv)
        text =
            "trial_id,trial_uid,seq,t_s,wall_time_utc,value,unit,mass_g,stable,raw,event,note,"
            "wall_unix_s,document\n";
    for (const auto& t : trials) {
        const auto rows = db::load_sample_rows(d, t.id);
        auto documents = trial_documents_json(d, t.id);
        if (format == ExportFormat::csv) {
            nlohmann::json doc = {{"format", export_format},
                                  {"documents", documents},
                                  {"pictures", pictures_json(d, t.id)}};
            text += fmt::format("{},{},,,,,,,,,,,,{}\n", t.id, t.uid, csv_field(doc.dump()));
            for (const auto& r : rows) {
                auto g = daq::ohaus::to_grams(r.value, r.unit);
                text += fmt::format("{},{},{},{},{},{},{},{},{},{},,,{},\n", t.id, t.uid, r.seq,
                                    r.t_s, db::utc_iso(r.wall_unix_s), r.value, csv_field(r.unit),
                                    g ? fmt::format("{}", *g) : std::string(), r.stable ? 1 : 0,
                                    csv_field(r.raw), r.wall_unix_s);
            }
            for (const auto& e : documents["events"])
                text += fmt::format(
                    "{},{},,{},,,,,,,{},{},,\n", t.id, t.uid,
                    e["t_s"].is_null() ? std::string() : fmt::format("{}", e["t_s"].get<double>()),
                    csv_field(e["kind"].get<std::string>()),
                    csv_field(e["note"].get<std::string>()));
            continue;
        }
        // JSON: the whole trial, as `import` reads it back.
        auto j = trial_detail_json(d, t);
        nlohmann::json samples = nlohmann::json::array();
        for (const auto& r : rows)
            samples.push_back({{"seq", r.seq},
                               {"t_s", r.t_s},
                               {"wall_unix_s", r.wall_unix_s},
                               {"value", r.value},
                               {"unit", r.unit},
                               {"stable", r.stable},
                               {"raw", r.raw}});
        j["format"] = export_format;
        j["samples"] = samples;
        j["raw_lines"] = documents["raw_lines"];
        j["documents"] = documents;
        j["pictures"] = pictures_json(d, t.id);
        docs.push_back(j);
    }
    if (format == ExportFormat::json) text = (as_array ? docs : docs[0]).dump(1) + "\n";
    return text;
}

void write_file_atomically(const std::string& path, const std::string& text) {
    auto tmp = path + ".partial";
    {
        std::ofstream f(tmp, std::ios::binary);
        if (!f) throw BadInput(fmt::format("cannot write {}", path));
        f << text;
        if (!f.flush()) {
            std::error_code ec;
            std::filesystem::remove(tmp, ec);
            throw std::runtime_error(fmt::format("writing {} failed", path));
        }
    }
    std::filesystem::rename(tmp, path);
}

}  // namespace siloflux::pipeline
