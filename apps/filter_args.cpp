#include "apps/filter_args.hpp"

#include <fmt/format.h>
#include <CLI/CLI.hpp>

#include <algorithm>

#include "apps/cli.hpp"

namespace siloflux::app {

void FilterArgs::add(CLI::App* c, bool with_status_and_excluded) {
    c->add_option("--grain", grain, "grain batch name");
    c->add_option("--d", d, "grain diameter in mm (within the batch's std. deviation)");
    c->add_option("--D", D, "aperture diameter in mm");
    c->add_option("--D-min", D_min, "smallest aperture diameter, mm");
    c->add_option("--D-max", D_max, "largest aperture diameter, mm");
    c->add_option("--ratio-min", ratio_min, "smallest D/d");
    c->add_option("--ratio-max", ratio_max, "largest D/d");
    c->add_option("--since", since, "created at or after (UTC, ISO 8601, e.g. 2026-12-01)");
    c->add_option("--until", until, "created before (UTC, ISO 8601)");
    c->add_option("--source", source, "bench, simulation, replay, liggghts or import");
    if (with_status_and_excluded) {
        c->add_option("--status", status, "recording, complete, aborted, failed or interrupted");
        c->add_flag("--excluded", excluded, "only trials excluded from campaigns");
    }
}

db::TrialFilter FilterArgs::filter() const {
    static const char* statuses[] = {"recording", "complete", "aborted", "failed", "interrupted"};
    if (status && std::none_of(std::begin(statuses), std::end(statuses),
                               [&](const char* s) { return *status == s; }))
        throw UsageError(fmt::format(
            "--status must be recording, complete, aborted, failed or interrupted, not '{}'",
            *status));
    static const char* sources[] = {"bench", "simulation", "replay", "liggghts", "import"};
    if (source && std::none_of(std::begin(sources), std::end(sources),
                               [&](const char* s) { return *source == s; }))
        throw UsageError(fmt::format(
            "--source must be bench, simulation, replay, liggghts or import, not '{}'", *source));
    for (auto [name, v] : {std::pair{"--d", d}, std::pair{"--D", D}, std::pair{"--D-min", D_min},
                           std::pair{"--D-max", D_max}, std::pair{"--ratio-min", ratio_min},
                           std::pair{"--ratio-max", ratio_max}})
        if (v && !(*v > 0)) throw UsageError(fmt::format("{} must be > 0, not {}", name, *v));
    db::TrialFilter f;
    f.grain = grain;
    f.d_mm = d;
    f.D_mm = D;
    f.D_min_mm = D_min;
    f.D_max_mm = D_max;
    f.ratio_min = ratio_min;
    f.ratio_max = ratio_max;
    f.since_utc = since;
    f.until_utc = until;
    f.status = status;
    f.source = source;
    f.excluded_only = excluded;
    return f;
}

nlohmann::json FilterArgs::json() const {
    nlohmann::json j = nlohmann::json::object();
    auto put = [&](const char* k, const auto& v) {
        if (v) j[k] = *v;
    };
    put("grain", grain);
    put("d_mm", d);
    put("D_mm", D);
    put("D_min_mm", D_min);
    put("D_max_mm", D_max);
    put("ratio_min", ratio_min);
    put("ratio_max", ratio_max);
    put("since", since);
    put("until", until);
    put("status", status);
    put("source", source);
    return j;
}

}  // namespace siloflux::app
