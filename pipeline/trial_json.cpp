#include "pipeline/trial_json.hpp"

#include "db/pictures.hpp"

namespace siloflux::pipeline {

nlohmann::json opt_json(const std::optional<double>& v) {
    return v ? nlohmann::json(*v) : nlohmann::json(nullptr);
}

nlohmann::json trial_json(const db::TrialSummary& t) {
    return {{"id", t.id},
            {"uid", t.uid},
            {"status", t.status},
            {"reason", t.reason},
            {"source", t.source},
            {"created_utc", t.created_utc},
            {"grain", t.grain.empty() ? nlohmann::json(nullptr) : nlohmann::json(t.grain)},
            {"d_mm", opt_json(t.d_mm)},
            {"aperture", t.aperture.empty() ? nlohmann::json(nullptr) : nlohmann::json(t.aperture)},
            {"D_mm", opt_json(t.D_mm)},
            {"ratio", opt_json(t.ratio)},
            {"fill_kg", opt_json(t.fill_kg)},
            {"samples", t.samples},
            {"bad_lines", t.bad_lines},
            {"excluded", t.excluded},
            {"exclusion_reason",
             t.excluded ? nlohmann::json(t.exclusion_reason) : nlohmann::json(nullptr)},
            {"silo", t.silo.empty() ? nlohmann::json(nullptr) : nlohmann::json(t.silo)},
            {"operator", t.operator_name},
            {"notes", t.notes},
            {"parent_trial_id",
             t.parent_trial_id ? nlohmann::json(*t.parent_trial_id) : nlohmann::json(nullptr)},
            {"copy_kind",
             t.copy_kind ? nlohmann::json(db::to_string(*t.copy_kind)) : nlohmann::json(nullptr)},
            {"copy_of_uid",
             t.copy_of_uid.empty() ? nlohmann::json(nullptr) : nlohmann::json(t.copy_of_uid)},
            {"time_scale", opt_json(t.time_scale)}};
}

nlohmann::json trial_detail_json(db::Database& d, const db::TrialSummary& t) {
    nlohmann::json j = trial_json(t);
    nlohmann::json ev = nlohmann::json::array();
    for (const auto& e : db::load_events(d, t.id))
        ev.push_back({{"t_s", opt_json(e.t_s)}, {"kind", e.kind}, {"note", e.note}});
    j["events"] = ev;
    const auto start = db::load_trial_start(d, t.id);
    auto settings = nlohmann::json::parse(start.settings_json, nullptr, false);
    j["settings"] = settings.is_discarded() ? nlohmann::json(nullptr) : settings;
    j["command"] = start.command;
    j["siloflux_version"] = db::trial_version(d, t.id);
    j["seed"] = start.seed ? nlohmann::json(*start.seed) : nlohmann::json(nullptr);
    j["tare_g"] = opt_json(start.tare_g);
    j["drop_height_mm"] = opt_json(start.drop_height_mm);
    j["temperature_c"] = opt_json(start.temperature_c);
    j["humidity_pct"] = opt_json(start.humidity_pct);
    nlohmann::json pics = nlohmann::json::array();
    for (const auto& p : db::list_trial_pictures(d, t.id))
        pics.push_back({{"name", p.name},
                        {"caption", p.caption},
                        {"t_s", opt_json(p.t_s)},
                        {"width_px", p.width_px},
                        {"height_px", p.height_px}});
    j["pictures"] = pics;
    return j;
}

}  // namespace siloflux::pipeline
