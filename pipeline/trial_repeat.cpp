#include "pipeline/trial_repeat.hpp"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <iterator>

#include "db/trials.hpp"
#include "pipeline/errors.hpp"

namespace siloflux::pipeline {

namespace {

using nlohmann::json;

// A scenario's value as a flag's argument: numbers as JSON writes them (shortest round trip).
std::string argument(const json& v) { return v.is_string() ? v.get<std::string>() : v.dump(); }

// The scenario a simulation stored, as `simulate` flags. Its keys are the `dem run` flags; the
// balance model's are the flags of `simulate` named in balance_flags.
void add_scenario(std::vector<std::string>& argv, const json& scenario, std::int64_t id) {
    // Left out: what simulate derives (the analysis window, the model), and the frames' folder
    // (a repeat would write over the first run's frames).
    static const char* const derived[] = {"analysis_window", "model", "dump", "dump-hz"};
    static const std::pair<const char*, const char*> balance_flags[] = {
        {"drop-height-mm", "--drop-height-mm"},
        {"filter-tau-s", "--filter-tau"},
        {"open-at-s", "--open-at"},
        {"noise-g", "--noise-g"}};
    for (auto it = scenario.begin(); it != scenario.end(); ++it) {
        const std::string& k = it.key();
        const json& v = it.value();
        if (std::find(std::begin(derived), std::end(derived), k) != std::end(derived)) continue;
        if (k == "balance") {
            if (!v.is_object())
                throw BadInput(
                    fmt::format("trial {}: its scenario's balance is not an object", id));
            for (auto b = v.begin(); b != v.end(); ++b) {
                const char* flag = nullptr;
                for (const auto& [key, f] : balance_flags)
                    if (b.key() == key) flag = f;
                if (!flag)
                    throw BadInput(fmt::format(
                        "trial {}: its scenario's balance key '{}' has no simulate flag", id,
                        b.key()));
                argv.insert(argv.end(), {flag, argument(b.value())});
            }
        } else if (v.is_boolean()) {
            if (v.get<bool>()) argv.push_back("--" + k);
        } else if (k == "dt" && v.is_number() && v.get<double>() == 0.0) {
            continue;  // 0: the automatic step, which is simulate's default
        } else if (v.is_number() || v.is_string()) {
            argv.insert(argv.end(), {"--" + k, argument(v)});
        } else {
            throw BadInput(fmt::format("trial {}: its scenario's '{}' is {}, no flag's value", id,
                                       k, v.dump()));
        }
    }
}

}  // namespace

RepeatCommand repeat_command(const db::Database& d, const std::string& db_path,
                             const std::string& id_or_uid) {
    const auto t = db::find_trial(d, id_or_uid);
    const auto start = db::load_trial_start(d, t.id);
    RepeatCommand r;
    r.trial_id = t.id;
    r.source = db::to_string(t.source);
    auto& argv = r.argv;
    auto add = [&](const std::string& flag, const std::string& v) {
        if (!v.empty()) argv.insert(argv.end(), {flag, v});
    };
    // A DEM trial of `simulate` (its scenario says so); a trial that `acquire` recorded from a
    // simulated balance (sim-scale, the demo's) is repeated as the bench's, below.
    const auto scenario = json::parse(start.scenario_json, nullptr, false);
    if (t.source == db::TrialSource::simulation && scenario.is_object() &&
        scenario.value("model", "") == "dem") {
        argv = {"siloflux", "simulate", "--db", db_path};
        add_scenario(argv, scenario, t.id);
        add("--grain", t.grain);
        add("--aperture", t.aperture);
        add("--silo", t.silo);
        return r;
    }
    auto settings = json::parse(start.settings_json, nullptr, false);
    if (!settings.is_object()) settings = json::object();
    argv = {"siloflux", "acquire", "--db", db_path};
    auto flag = [&](const char* key, const std::string& f) {
        if (settings.contains(key) && settings[key].is_boolean() && settings[key].get<bool>())
            argv.push_back(f);
    };
    // A trial not recorded from a port (an import, a replay): the port is for the operator to
    // give.
    const std::string port = settings.value("port", "");
    r.needs_port = port.empty() || port == "memory";
    add("--port", r.needs_port ? "PORT" : port);
    if (settings.contains("baud") && settings["baud"].is_number_integer())
        add("--baud", std::to_string(settings["baud"].get<int>()));
    add("--mode", settings.value("mode", ""));
    flag("tare", "--tare");
    flag("until_drained", "--until-drained");
    if (settings.contains("duration_s") && settings["duration_s"].is_number())
        add("--duration", fmt::format("{:g}", settings["duration_s"].get<double>()));
    add("--grain", t.grain);
    add("--aperture", t.aperture);
    add("--silo", t.silo);
    if (t.fill_kg) add("--fill-kg", fmt::format("{:g}", *t.fill_kg));
    if (start.drop_height_mm) add("--drop-height-mm", fmt::format("{:g}", *start.drop_height_mm));
    if (start.tare_g) add("--tare-g", fmt::format("{:g}", *start.tare_g));
    add("--operator", t.operator_name);
    add("--repeat-of", std::to_string(t.id));
    return r;
}

}  // namespace siloflux::pipeline
