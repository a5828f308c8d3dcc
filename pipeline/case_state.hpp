// How a campaign's case ended, for the mini-DEM's campaigns and for LIGGGHTS imports alike: an
// enum here, its name where a line or JSON is written.
#pragma once

#include <nlohmann/json.hpp>

namespace siloflux::pipeline {

enum class CaseState {
    done_before,  // a trial of it was in the database already
    recorded,     // simulated and recorded now
    imported,     // a LIGGGHTS run's results imported now
    unfinished,   // a LIGGGHTS run not ended yet (no marker)
    failed,       // the run failed, or its results could not be recorded
};

constexpr const char* to_string(CaseState s) {
    switch (s) {
        case CaseState::done_before:
            return "done-before";
        case CaseState::recorded:
            return "recorded";
        case CaseState::imported:
            return "imported";
        case CaseState::unfinished:
            return "unfinished";
        case CaseState::failed:
            break;
    }
    return "failed";
}

inline void to_json(nlohmann::json& j, CaseState s) { j = to_string(s); }

}  // namespace siloflux::pipeline
