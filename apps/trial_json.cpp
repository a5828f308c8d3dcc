#include "apps/trial_json.hpp"

#include <SQLiteCpp/Statement.h>

namespace siloflux::app {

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
             t.excluded ? nlohmann::json(t.exclusion_reason) : nlohmann::json(nullptr)}};
}

nlohmann::json trial_detail_json(db::Database& d, const db::TrialSummary& t) {
    nlohmann::json j = trial_json(t);
    nlohmann::json ev = nlohmann::json::array();
    for (const auto& e : db::load_events(d, t.id))
        ev.push_back({{"t_s", opt_json(e.t_s)}, {"kind", e.kind}, {"note", e.note}});
    j["events"] = ev;
    SQLite::Statement q(d.sql(),
                        "SELECT settings_json, coalesce(command,''), siloflux_version, "
                        "coalesce(operator,''), coalesce(notes,'') FROM trials WHERE id = ?");
    q.bind(1, t.id);
    if (q.executeStep()) {
        j["settings"] = nlohmann::json::parse(q.getColumn(0).getString(), nullptr, false);
        j["command"] = q.getColumn(1).getString();
        j["siloflux_version"] = q.getColumn(2).getString();
        j["operator"] = q.getColumn(3).getString();
        j["notes"] = q.getColumn(4).getString();
    }
    return j;
}

}  // namespace siloflux::app
