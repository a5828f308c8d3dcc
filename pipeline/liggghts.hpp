// Runs beyond one machine: a LIGGGHTS deck for a scenario written into a folder (export), and a
// finished LIGGGHTS run stored as a trial (import), through the same analysis as every other
// trial. The deck and the run's files are sim/liggghts.hpp's; docs/simulation.md describes them.
#pragma once

#include <nlohmann/json.hpp>

#include <filesystem>
#include <string>

#include "pipeline/dem_runner.hpp"
#include "pipeline/trial_analysis.hpp"
#include "sim/liggghts.hpp"

namespace siloflux::pipeline {

// The deck for `args` (validated like `dem run`), filling for `fill_s`; throws BadInput.
sim::liggghts::Deck make_liggghts_deck(const DemArgs& args, double fill_s);

// The deck of a scenario file (`liggghts export SCENARIO DIR`): its run, and the deck, whose
// manifest keeps the scenario's catalog names ("grain", "aperture", "silo") for the import.
struct ScenarioDeck {
    DemArgs args;
    sim::liggghts::Deck deck;
};
ScenarioDeck make_scenario_deck(const std::string& scenario_path, double fill_s);

// Writes `deck` into `dir` through a sibling folder moved into place: never a half-written deck.
// A folder that exists and is not empty is refused (BadInput) unless `force`.
void write_deck(const sim::liggghts::Deck& deck, const std::string& dir, bool force);

// Puts the files of the finished folder `tmp` into `target`: the folder itself when `target`
// does not exist, else file by file over what is there (a --force export).
void move_into_place(const std::filesystem::path& tmp, const std::filesystem::path& target);

struct LiggghtsImport {
    std::string dir, db, grain, aperture, silo;
    std::string command;  // the command line, stored with the trial
    // Stored with the scenario (a campaign's {"campaign", "case"}).
    nlohmann::json extra_scenario = nlohmann::json::object();
    // Draws the pictures stored with the trial from the run's slices (the deck's write_dump
    // files); empty, or a deck without them: none.
    PictureMaker pictures;
    // A run that ended before its deck's end (cut off by a time limit or a kill) is refused;
    // with `partial` it is stored, as interrupted, its end said.
    bool partial = false;
    // The same manifest and mass file imported before are refused; with `again`, stored again
    // as a copy of the first.
    bool again = false;
};

struct ImportedRun {
    std::int64_t trial_id = 0;
    std::size_t samples = 0;
    int snapshots = 0;
    double duration_s = 0;
    nlohmann::json dem;  // the engine's own Q and aperture fields, as stored
    TrialAnalysis analysis;
    double phi_A = 0, flux_from_fields_kg_s = 0;
    std::vector<std::string> pictures;  // the names stored
    std::string pictures_error;         // why none could be (the trial is kept all the same)
};

// Reads the run in `dir` (its manifest, M(t), the aperture dumps, the slices), checks the catalog
// names before anything is written, stores the trial (source liggghts) in one transaction, its
// pictures, the engine's record, and analyses it. Throws BadInput (or sim::liggghts::BadFile)
// naming the file.
ImportedRun import_liggghts_run(const LiggghtsImport& what);

}  // namespace siloflux::pipeline
