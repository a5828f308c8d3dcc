// LIGGGHTS, the cluster engine: the deck for the same silo, grains and contact model as the
// mini-DEM, and the readers of a finished run's files. The deck's files are described in
// docs/simulation.md; what the pipeline does with them is pipeline/liggghts.hpp.
#pragma once

#include <nlohmann/json.hpp>

#include <array>
#include <cmath>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "core/errors.hpp"
#include "sim/dem/silo.hpp"

namespace siloflux::sim::liggghts {

// A run's file that cannot be read as LIGGGHTS writes it, naming the file and line.
class BadFile : public InputError {
  public:
    using InputError::InputError;
};

inline constexpr const char* manifest_name = "siloflux-export.json";
inline constexpr const char* mass_name = "mass.txt";
inline constexpr const char* dump_dir = "aperture";
// Restart files of the discharge (restart_dir/silo.<step>.restart, LIGGGHTS' write of the full
// state), the deck that resumes from one (-var restart_file FILE), and the file its M(t) goes
// to until the job puts it after mass.txt's rows to the restart's step.
inline constexpr const char* restart_dir = "restart";
inline constexpr const char* resume_deck_name = "in.resume";
inline constexpr const char* mass_resume_name = "mass.resume.txt";

// What the deck runs beside the silo itself: seconds of fill (all grains inserted at once, as the
// mini-DEM's --fill pack) and of discharge, how often M(t) is printed and the aperture dumped.
struct DeckRun {
    double fill_s = 1.5, discharge_s = 2.0, rate_hz = 200, snapshot_hz = 20;
    // Every grain as ParaView reads it (LIGGGHTS' `dump custom/vtk`, one .vtp a frame in
    // grains_dump_dir), this many frames a second from the opening on; none when 0.
    double grains_dump_hz = 0;
};

inline constexpr const char* grains_dump_dir = "grains";
// The grains that cross the plane y = 0 at the opening, mid-discharge and the end
// (`write_dump`, the text format of read_dump below), for the pictures of `dem run --out`:
// slices_dir/slice_<name>.txt, name opening, mid, end.
inline constexpr const char* slices_dir = "slices";
inline constexpr std::array<const char*, 3> slice_names = {"opening", "mid", "end"};

// The files of a deck, by name, with their text.
struct Deck {
    std::vector<std::pair<std::string, std::string>> files;
    std::vector<std::string> folders;  // made empty beside the files (the dumps' folders)
    nlohmann::json manifest;  // siloflux-export.json: the scenario and what the import needs
};

// The deck for a validated configuration; `scenario` (the `dem run` keys) goes into the manifest
// with "model": "liggghts" and the pack fill.
Deck make_deck(const dem::SiloConfig& config, const DeckRun& run, nlohmann::json scenario);

// An ASCII STL of the base plate with its hole (an annulus from D/2 to r_out) and of the plug
// that closes the hole while the silo fills. `segments` around the circle.
std::string plate_stl(double D_m, double r_out_m, int segments);
std::string plug_stl(double D_m, double overlap_m, int segments);

// The deck's M(t): the mass in the silo printed every few steps after the opening, as
// t = (step - open_step) dt and M_out = M(open) - M(t). Throws BadFile. A last line that was
// cut while being written (no line end, or fewer fields than a row has: what a run killed at a
// time limit leaves) is never a row: it is left out and kept in `torn_last_line`.
struct MassSeries {
    std::vector<double> t_s, m_out_kg;
    std::vector<std::string> raw;  // each row as printed
    double m_open_kg = NAN;
    std::string torn_last_line;
};
MassSeries read_mass_file(const std::filesystem::path& path, long open_step, double dt);

// One LAMMPS-style text dump (ITEM: TIMESTEP / NUMBER OF ATOMS / BOX BOUNDS / ATOMS id x y z ...).
// Throws BadFile.
struct DumpFrame {
    long step = 0;
    std::vector<dem::Vec3> x, v;
    std::vector<double> r;
};
DumpFrame read_dump(const std::filesystem::path& path);

}  // namespace siloflux::sim::liggghts
