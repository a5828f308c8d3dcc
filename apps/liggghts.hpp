// Runs beyond one machine: a LIGGGHTS deck for the same silo, grains and contact model as the
// mini-DEM (export), and a finished LIGGGHTS run stored as a trial (import). The deck's files
// and the import's checks are described in docs/simulation.md.
#pragma once

#include <nlohmann/json.hpp>

#include <string>
#include <vector>

#include "apps/dem_runner.hpp"

namespace siloflux::app {

// The files of an exported deck, by name, with their text.
struct LiggghtsDeck {
    std::vector<std::pair<std::string, std::string>> files;
    nlohmann::json manifest;  // siloflux-export.json: the scenario and what the import needs
};

// Builds the deck for `args` (validated like `dem run`); throws UsageError.
LiggghtsDeck make_liggghts_deck(const DemArgs& args, double fill_s);

// An ASCII STL of the base plate with its hole (an annulus from D/2 to r_out) and of the plug
// that closes the hole while the silo fills. `segments` around the circle.
std::string plate_stl(double D_m, double r_out_m, int segments);
std::string plug_stl(double D_m, double overlap_m, int segments);

}  // namespace siloflux::app
