// One DEM run as `dem run` and `simulate` do it: the silo filled, discharged, M(t), the aperture
// fields and Q over the steady interval. The parameters are the `dem run` flags; a scenario file
// is JSON whose keys are the same names ("d", "D", "silo-d", "grains", ...).
#pragma once

#include <nlohmann/json.hpp>

#include <atomic>
#include <cmath>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "analysis/flux_fit.hpp"
#include "db/pictures.hpp"
#include "sim/dem/aperture_fields.hpp"
#include "sim/dem/silo_config.hpp"

namespace siloflux::pipeline {

struct DemArgs {
    double d_mm = 2.0, d_std_mm = 0.0, rho = 2500, D_mm = 10.0, silo_d_mm = 40.0;
    std::optional<int> grains;
    std::optional<double> fill_kg;
    double discharge_s = 2.0, rate_hz = 200, dt = 0, snapshot_hz = 20;
    std::uint64_t seed = 1;
    int threads = 1;
    bool no_recycle = false;
    // rain, or pack: all grains at once, as the LIGGGHTS deck inserts them
    sim::dem::SiloConfig::FillMode fill = sim::dem::SiloConfig::FillMode::rain;
    double fall_s = 1.5;  // pack: seconds they fall before the settling test
    double e = 0.5, E = 1e6, nu = 0.2, mu_s = 0.5, mu_r = 0.01;
    // The grains as a ParaView time series (sim/vtk.hpp) into this folder, `dump_hz` frames a
    // second of the discharge from the opening on; none when empty.
    std::string dump_dir;
    double dump_hz = 20;
    // A packing to open instead of filling (pipeline/packing.hpp, `dem fill --save`); none when
    // empty.
    std::string packing;

    // Reads a scenario's keys; throws BadInput naming an unknown key or a bad value.
    void from_json(const nlohmann::json& j, const std::string& where);
    nlohmann::json to_json() const;
    sim::dem::SiloConfig config() const;  // validated; throws BadInput
};

// A thin vertical slice through the silo's axis, for a picture: the grains that cross the plane
// y = 0, each as its section there (a disc of radius sqrt(r^2 - y^2)), with its speed.
struct DemSlice {
    std::string name;  // opening, mid, end
    double t_s = 0;    // since the opening
    std::vector<double> x, z, r, speed;
};

struct DemRun {
    sim::dem::SiloConfig config;
    std::vector<sim::dem::OutflowSample> samples;  // M_out(t), t = 0 at the opening
    sim::dem::ApertureFields::Result fields;
    double fill_kg = 0;  // the grains in the silo at the opening
    analysis::FluxResult q;
    analysis::WindowConfig window;
    nlohmann::json json;           // everything `dem run --json` prints
    int dump_frames = 0;           // frames written into args.dump_dir
    std::vector<DemSlice> slices;  // at the opening, mid-discharge and the end
    // Set when `stop` came during the discharge of a run that keeps what it computed: the
    // simulated time of its last sample. The samples, fields and Q are those up to it.
    std::optional<double> stopped_at_s;
};

// Whether a grain at x of radius r crosses the plane y = 0 (the slice through the axis).
inline bool in_slice(sim::dem::Vec3 x, double r) { return std::abs(x.y) < r; }

// The slice through the axis of grains at x with velocities v and radii r: those that cross the
// plane y = 0 (in_slice), each as its section there, with its speed.
DemSlice slice_through_axis(std::string name, double t_s, const std::vector<sim::dem::Vec3>& x,
                            const std::vector<sim::dem::Vec3>& v, const std::vector<double>& r);

// Draws a run's pictures to store with its trial (the report's slices through the axis: the
// pipeline does not draw); reads the run's config and slices. Empty: no pictures.
using PictureMaker = std::function<std::vector<db::TrialPicture>(const DemRun&)>;

inline constexpr const char* dump_collection_name = "grains.pvd";
inline constexpr const char* dump_silo_name = "silo.vtp";  // the walls and the base, once

// The steady interval of S.III: 0.5-2.5 kg discharged, else from 0.3 s after the opening.
analysis::WindowConfig dem_window(double discharge_s, double rate_hz);

// `stop` (the CLI's SIGINT/SIGTERM flag) ends the run with an exception while filling, and
// during the discharge too unless `keep_partial`: then the run returns what it computed, with
// `stopped_at_s` set and its JSON's "partial" saying so.
// Checkpoints of a run's discharge (`dem run --checkpoint FILE`): the run's full state written
// whole into `file` at least every `every_s` seconds of wall time, and removed when the run ends
// (one stopped keeps its last). `resume`: a checkpoint to go on from instead of filling; the run's
// arguments are then the checkpoint's (checkpoint_args). The resumed run's M(t) and aperture
// fields are those of the run without a break, bit for bit.
struct DemCheckpoints {
    std::string file;
    double every_s = 300;
    std::string resume;
};
// The arguments of the run a checkpoint is of; BadInput naming the file when it is not a whole
// checkpoint (truncated, damaged, not one).
DemArgs checkpoint_args(const std::string& path);

DemRun run_dem(const DemArgs& args, bool progress_bar, const std::atomic<bool>& stop,
               bool keep_partial = false, const DemCheckpoints& checkpoints = {});

}  // namespace siloflux::pipeline
