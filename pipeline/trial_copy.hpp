// The rules for a copy of a trial (a replay, a reparse of its capture, an import of a siloflux
// export), written once: which discharge it records, on what clock, its parent, and the
// original's catalog entries and fill where the copy was given none.
#pragma once

#include <optional>
#include <string>

#include "db/database.hpp"
#include "db/trials.hpp"

namespace siloflux::pipeline {

// What a copy knows of the trial it copies. When this database holds that trial (by `uid`), its
// stored copy fields fill in what is not given here (an empty copy_of_uid, no time_scale).
struct CopiedTrial {
    std::string uid;                   // the trial copied
    std::string copy_of_uid;           // that trial's own copy_of_uid (it was itself a copy)
    std::optional<double> time_scale;  // that trial's clock against its discharge's
};

// Sets the copy fields of `copy`: `kind`; copy_of_uid, the discharge's uid (the original's own,
// or what the original itself copied); time_scale, `speed` times the original's (a replay played
// twice as fast and recorded in real time runs on a clock twice as fast); parent_trial_id when
// this database holds the original, and from it each of grain, aperture, silo and fill that
// `copy` has none of. Returns the original's id here, if it is here.
std::optional<std::int64_t> mark_copy(db::Database& d, db::TrialStart& copy, db::CopyKind kind,
                                      const CopiedTrial& original, double speed = 1.0);

}  // namespace siloflux::pipeline
