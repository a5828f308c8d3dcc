// Merging one siloflux database into another, trial by trial, by uid (`siloflux sync`): a rig's
// own database into the lab's, or the databases of a Slurm array's tasks into one. A trial is
// the same trial in both files: its uid, its documents (start, samples, raw lines, events, stop,
// pictures) and its records (analyses, exclusion). The merge never changes a trial's documents
// and never invents one; what it cannot keep whole it refuses, naming the trial and the field.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "db/database.hpp"

namespace siloflux::db {

struct MergedTrial {
    enum class State {
        inserted,   // absent from the target: copied whole, as the same trial (same uid)
        identical,  // present with the same documents and records: nothing to do
        updated,    // present with the same documents: the records it lacked were added
        skipped,    // left alone, for `message`'s reason (still recording, deleted there)
        refused,    // present with other documents, or a catalog entry that differs
    };
    std::string uid;
    std::int64_t from_id = 0;             // its id in the source
    std::optional<std::int64_t> into_id;  // its id in the target, when it is there
    State state = State::skipped;
    std::string message;
    int records_added = 0;  // analyses and an exclusion (updated)
};

const char* to_string(MergedTrial::State s);

// Merges every finished trial of the database file `from` into `into`, in one transaction: all
// of it or, on an error, nothing. Catalog entries (grains, apertures, silos, balances) go by
// name (a balance by model and serial); one that the target has with other values refuses the
// trial that uses it. A trial the source is still recording (no stop) is skipped, to be synced
// once it ends; one deleted from the target is not brought back. Throws BadInput when `from` is
// not a siloflux database of this schema, or is `into` itself.
std::vector<MergedTrial> merge_trials(Database& into, const std::string& from);

}  // namespace siloflux::db
