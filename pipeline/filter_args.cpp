#include "pipeline/filter_args.hpp"

#include <fmt/format.h>

#include <algorithm>

#include "pipeline/errors.hpp"

namespace siloflux::pipeline {

std::string param_name(const std::string& query_name, ParamNames names) {
    if (names == ParamNames::query) return query_name;
    std::string flag = "--" + query_name;
    std::replace(flag.begin(), flag.end(), '_', '-');
    return flag;
}

db::TrialFilter FilterArgs::filter(ParamNames names) const {
    db::TrialFilter f;
    if (status) {
        f.status = db::parse_status(*status);
        if (!f.status)
            throw BadInput(fmt::format("{} must be {}, not '{}'", param_name("status", names),
                                       db::status_names(), *status));
    }
    if (source) {
        f.source = db::parse_source(*source);
        if (!f.source)
            throw BadInput(fmt::format("{} must be {}, not '{}'", param_name("source", names),
                                       db::source_names(), *source));
    }
    for (auto [name, v] : {std::pair{"d", d}, std::pair{"D", D}, std::pair{"D_min", D_min},
                           std::pair{"D_max", D_max}, std::pair{"ratio_min", ratio_min},
                           std::pair{"ratio_max", ratio_max}})
        if (v && !(*v > 0))
            throw BadInput(fmt::format("{} must be > 0, not {}", param_name(name, names), *v));
    try {
        if (since) f.since_utc = db::check_utc_date(*since, param_name("since", names));
        if (until) f.until_utc = db::check_utc_date(*until, param_name("until", names));
    } catch (const db::BadInput& e) {
        throw BadInput(e.what());
    }
    f.grain = grain;
    f.d_mm = d;
    f.D_mm = D;
    f.D_min_mm = D_min;
    f.D_max_mm = D_max;
    f.ratio_min = ratio_min;
    f.ratio_max = ratio_max;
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

std::pair<double, double> parse_pair(const std::string& text, const std::string& what) {
    auto comma = text.find(',');
    try {
        if (comma == std::string::npos) throw std::invalid_argument("no comma");
        std::size_t a = 0, b = 0;
        double x = std::stod(text.substr(0, comma), &a);
        double y = std::stod(text.substr(comma + 1), &b);
        if (a != comma || b != text.size() - comma - 1) throw std::invalid_argument("trailing");
        return {x, y};
    } catch (const std::exception&) {
        throw BadInput(fmt::format(
            "{} takes two numbers separated by a comma, like 0.5,2; not '{}'", what, text));
    }
}

std::optional<analysis::WindowConfig> window_from(const std::optional<std::string>& window_kg,
                                                  const std::optional<std::string>& time_window,
                                                  ParamNames names) {
    if (!window_kg && !time_window) return std::nullopt;
    analysis::WindowConfig w;
    if (window_kg)
        std::tie(w.m_lo_kg, w.m_hi_kg) = parse_pair(*window_kg, param_name("window_kg", names));
    if (time_window)
        std::tie(w.t_delay_s, w.t_len_s) =
            parse_pair(*time_window, param_name("time_window", names));
    try {
        w.validate();
    } catch (const std::invalid_argument& e) {
        throw BadInput(e.what());
    }
    return w;
}

}  // namespace siloflux::pipeline
