// One simulated trial: the DEM's discharge behind the balance model, recorded from a simulated
// balance through the real driver (on a pseudo-terminal in real time, or through a memory
// stream on a simulated clock), stored and analysed beside the DEM's own flux. `simulate`, its
// campaigns and the demo all go through here.
#pragma once

#include <nlohmann/json.hpp>

#include <atomic>
#include <functional>
#include <optional>
#include <string>
#include <string_view>

#include "db/trials.hpp"
#include "pipeline/acquisition.hpp"
#include "pipeline/dem_runner.hpp"

namespace siloflux::pipeline {

enum class Transport { pty, memory };
const char* to_string(Transport t);                            // pty, memory
std::optional<Transport> parse_transport(std::string_view s);  // to_string's names

struct SimulateArgs {
    DemArgs dem;
    std::string scenario, db, grain, aperture, silo;
    double drop_height_mm = 300, filter_tau_s = 0.15, open_at_s = 2.0, noise_g = 0.01;
    Transport transport = Transport::pty;
    bool json = false, quiet = false;
    nlohmann::json extra_scenario =
        nlohmann::json::object();  // stored with the scenario (campaign, case)
    std::string command;           // the command line, stored with the trial
    // Why a recording was interrupted, for its stop record (the CLI's: which signal came).
    InterruptReason interrupt_reason = unexplained_interrupt;

    // The balance model's keys of a scenario's "balance" object (drop-height-mm, filter-tau-s,
    // open-at-s, noise-g); throws BadInput naming a bad one.
    void balance_from_json(const nlohmann::json& b, const std::string& where);
};

// Validated arguments with the catalog references resolved: nothing has run yet.
struct PreparedTrial {
    SimulateArgs args;
    db::TrialStart start;
    nlohmann::json scenario;
};

// The catalog names a scenario gives ("grain", "aperture", "silo": names, not the run's d or
// D), each taken where the command line gave none. Throws BadInput, naming `where`, for a value
// that is not a name.
void names_from_scenario(const nlohmann::json& scenario, const std::string& where,
                         std::string& grain, std::string& aperture, std::string& silo);

// The catalog names of a simulated run (mini-DEM or LIGGGHTS) into `start`: the database must
// exist and hold them, the grain's d and the aperture's D must be the run's. Throws BadInput.
void resolve_run_catalog(const std::string& db_path, const DemArgs& run, const std::string& grain,
                         const std::string& aperture, const std::string& silo,
                         db::TrialStart& start);

// Checks every value and the catalog names against `args.db`; throws BadInput.
PreparedTrial prepare_simulated_trial(const SimulateArgs& args);

// Draws `run`'s pictures with `pictures` and stores them with trial `trial_id`, for either engine.
// A picture that cannot be drawn or stored costs the trial nothing: `error` says why none was
// stored. Nothing is drawn when `pictures` is empty or the run has no slices.
struct StoredPictures {
    std::vector<std::string> names;
    std::string error;
};
StoredPictures store_run_pictures(db::Database& d, std::int64_t trial_id, const DemRun& run,
                                  const PictureMaker& pictures);

// Records `run` through the simulated balance into the database, analyses it and stores the
// DEM's own results with it, and the pictures `pictures` draws of it. Returns what
// `simulate --json` prints; "status" says whether the trial completed, "ok" whether a flux was
// found, "pictures" the names stored (or "pictures_error" why none could be: the trial and its
// analysis are kept). `interrupt` ends the recording 'aborted'.
nlohmann::json record_simulated_trial(const PreparedTrial& p, const DemRun& run,
                                      const std::atomic<bool>& interrupt,
                                      const PictureMaker& pictures = {});

}  // namespace siloflux::pipeline
