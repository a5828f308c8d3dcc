// dem run: the mini-DEM of the silo, with M(t) and the fitted Q.
#include <fmt/format.h>
#include <CLI/CLI.hpp>

#include <filesystem>
#include <fstream>
#include <memory>

#include "apps/cli.hpp"
#include "pipeline/dem_runner.hpp"
#include "pipeline/packing.hpp"
#include "report/report.hpp"

namespace siloflux::app {

void add_dem_options(CLI::App* r, pipeline::DemArgs& a) {
    r->add_option("--d", a.d_mm, "grain diameter, mm")->capture_default_str();
    r->add_option("--d-std", a.d_std_mm, "standard deviation of the diameter, mm")
        ->capture_default_str();
    r->add_option("--rho", a.rho, "grain density, kg/m3")->capture_default_str();
    r->add_option("--D", a.D_mm, "aperture diameter, mm")->capture_default_str();
    r->add_option("--silo-d", a.silo_d_mm, "silo inner diameter, mm")->capture_default_str();
    r->add_option("--grains", a.grains, "number of grains (default 2000)");
    r->add_option("--fill-kg", a.fill_kg, "or the mass filled in, kg");
    r->add_option("--discharge-s", a.discharge_s, "simulated seconds of discharge")
        ->capture_default_str();
    r->add_option("--seed", a.seed, "random seed")
        ->capture_default_str()
        ->check(whole_number_check());
    r->add_option("--threads", a.threads,
                  "OpenMP threads (below 500 grains per thread the silo runs on one)")
        ->capture_default_str();
    r->add_option("--rate-hz", a.rate_hz, "M(t) sampling rate")->capture_default_str();
    r->add_option("--snapshot-hz", a.snapshot_hz, "aperture snapshots per second (the paper: 20)")
        ->capture_default_str();
    r->add_option("--dt", a.dt, "time step, s (default: a tenth of the Rayleigh time)");
    r->add_option("--e", a.e, "coefficient of restitution")->capture_default_str();
    r->add_option("--E", a.E, "Young's modulus, Pa")->capture_default_str();
    r->add_option("--nu", a.nu, "Poisson ratio")->capture_default_str();
    r->add_option("--mu-s", a.mu_s, "sliding friction")->capture_default_str();
    r->add_option("--mu-r", a.mu_r, "rolling friction (CDT)")->capture_default_str();
    r->add_flag("--no-recycle", a.no_recycle, "do not put grains that left back on top");
    add_choice_option(
        r, "--fill",
        [&a](const std::string& v) {
            const auto f = sim::dem::parse_fill_mode(v);
            if (f) a.fill = *f;
            return f.has_value();
        },
        "rain or pack", sim::dem::to_string(a.fill),
        "rain: layer by layer from above the column, as the lab's funnel; pack: all at once at "
        "random in a tall cylinder, as the LIGGGHTS deck inserts them");
    r->add_option("--fall-s", a.fall_s,
                  "with --fill pack: seconds the grains fall before the settling test")
        ->capture_default_str();
    r->add_option("--dump", a.dump_dir,
                  "folder for the grains as a ParaView time series (grains.pvd and one .vtp a "
                  "frame, from the opening on)");
    r->add_option("--dump-hz", a.dump_hz, "with --dump: frames per second of the discharge")
        ->capture_default_str();
}

namespace {

namespace fs = std::filesystem;

struct DemCommand {
    pipeline::DemArgs dem;
    pipeline::DemCheckpoints checkpoints;
    std::string out;
    bool json = false, quiet = false;
    CLI::App* cmd = nullptr;  // for --resume: which of the run's flags were given
};

// The run's files, written into a folder beside `out` and put in its place only when whole: an
// earlier run's files there stay as they were until then (and when this run fails).
void write_out(const std::string& out, const pipeline::DemRun& run) {
    const fs::path dir(out);
    const fs::path tmp = dir.string() + ".partial";
    std::error_code ec;
    fs::remove_all(tmp, ec);
    fs::create_directories(dir, ec);
    if (!ec) fs::create_directories(tmp, ec);
    if (ec)
        throw std::runtime_error(fmt::format("cannot create {}: {}", tmp.string(), ec.message()));
    {
        std::ofstream csv(tmp / "mass_out.csv");
        csv << "t_s,mass_out_kg\n";
        for (const auto& s : run.samples)
            csv << fmt::format("{:.6f},{:.9g}\n", s.t_s, s.mass_out_kg);
        std::ofstream js(tmp / "run.json");
        js << run.json.dump(2) << "\n";
        if (!csv.flush() || !js.flush())
            throw std::runtime_error(fmt::format("cannot write into {}", tmp.string()));
    }
    // Pictures of the grains in a slice through the axis: the opening, mid-discharge, the end.
    std::vector<std::string> names = {"mass_out.csv", "run.json"};
    for (const auto& f : report::write_slices(run, tmp.string()))
        names.push_back(fs::path(f).filename().string());
    for (const auto& name : names) {
        fs::rename(tmp / name, dir / name, ec);
        if (ec)
            throw std::runtime_error(
                fmt::format("cannot put {} into {}: {}", name, out, ec.message()));
    }
    fs::remove_all(tmp, ec);
}

int run_dem_command(DemCommand& a) {
    if (!a.checkpoints.resume.empty()) {
        // The run is the checkpoint's: its flags may not be given again (a different grain or
        // aperture would not be the run it is of). The outputs and the checkpoints are this run's.
        for (const auto* o : a.cmd->get_options()) {
            const auto name = o->get_name();
            if (o->count() > 0 && name != "--resume" && name != "--out" && name != "--json" &&
                name != "--quiet" && name != "--checkpoint" && name != "--checkpoint-every-s")
                throw UsageError(fmt::format(
                    "{} with --resume: the run's flags are the checkpoint's, as it was started",
                    name));
        }
        a.dem = pipeline::checkpoint_args(a.checkpoints.resume);
        // It goes on writing its checkpoint where it was: cut off again, it resumes again.
        if (a.checkpoints.file.empty()) a.checkpoints.file = a.checkpoints.resume;
    }
    if (!a.checkpoints.file.empty() && !(a.checkpoints.every_s > 0))
        throw UsageError(
            fmt::format("--checkpoint-every-s must be above 0 s, not {}", a.checkpoints.every_s));
    a.dem.config();  // bad values before anything is written
    if (!a.out.empty()) {
        std::error_code ec;
        if (fs::exists(a.out, ec) && !fs::is_directory(a.out, ec))
            throw UsageError(fmt::format("--out {} exists and is not a folder", a.out));
        // The folder the files are written into first must be possible before the run, not
        // found impossible after it (a folder under /proc, a read-only disk).
        const fs::path probe = a.out + ".partial";
        if (!fs::exists(probe, ec)) {
            fs::create_directories(probe, ec);
            if (ec)
                throw UsageError(
                    fmt::format("--out {}: cannot create a folder there: {}", a.out, ec.message()));
            fs::remove(probe, ec);
        }
    }
    install_signal_handlers();
    // Ctrl-C during the discharge keeps what was computed: the run comes back partial.
    auto run = pipeline::run_dem(a.dem, !a.quiet, interrupted, true, a.checkpoints);
    const auto& q = run.q;
    const auto& f = run.fields;
    const auto& c = run.config;
    const bool flux = q.ok && q.classification != analysis::FlowClass::no_flow;
    const bool partial = run.stopped_at_s.has_value();
    if (partial)
        fmt::print(
            stderr,
            "dem run: interrupted at {:.2f} s of the {:g} s discharge; what was computed "
            "up to then is kept{}\n",
            *run.stopped_at_s, a.dem.discharge_s,
            a.out.empty() ? "" : fmt::format(", in {}.interrupted (run.json: \"partial\")", a.out));
    if (!a.out.empty()) {
        // A run without a flux, or cut short, leaves an earlier run's files in --out as they
        // were: its own go beside them.
        const std::string where =
            partial ? a.out + ".interrupted" : (flux ? a.out : a.out + ".failed");
        write_out(where, run);
        if (!flux && !partial)
            fmt::print(stderr,
                       "dem run: no flux, so {} is left as it was; this run's files are in {}\n",
                       a.out, where);
    }
    if (a.json) {
        fmt::print("{}\n", run.json.dump(2));
    } else {
        const double sqrt_gD = std::sqrt(c.g * c.D_m);
        fmt::print("{} grains (d = {} mm) through D = {} mm (D/d = {:.1f}), {}: ", c.grains,
                   a.dem.d_mm, a.dem.D_mm, a.dem.D_mm / a.dem.d_mm,
                   partial ? fmt::format("{:.2f} s of the {:g} s discharge (interrupted)",
                                         *run.stopped_at_s, a.dem.discharge_s)
                           : fmt::format("{:.2f} s of discharge", a.dem.discharge_s));
        if (flux) {
            fmt::print("Q = {} kg/s (95 %: ± {}; {} window; {})\n",
                       value_with_error(q.Q_kg_s, q.Q_se_kg_s), two_digits(q.Q_ci95_kg_s),
                       analysis::to_string(q.rule), analysis::to_string(q.classification));
            fmt::print(
                "aperture fields ({} snapshots): <phi>_A = {:.3f}, <u_z>_A = {:.3f} sqrt(gD) "
                "(phase average; "
                "area average of the profile {:.3f}), u_c = {:.3f} sqrt(gD), rho A <u_z phi>_A = "
                "{:.5f} kg/s, "
                "covariance error {:.2f} %\n",
                f.snapshots, f.phi_A, f.u_phase_A / sqrt_gD, f.u_area_A / sqrt_gD,
                f.u_centre / sqrt_gD, f.flux_kg_s(c.material.rho), 100 * f.covariance_error);
        } else {
            // A no-flow result's message says "no flow" itself.
            if (q.classification == analysis::FlowClass::no_flow)
                fmt::print("{}\n", q.message);
            else
                fmt::print("no flux: {}\n", q.message);
        }
        // The steps this run computed; a packing's or a checkpoint's came before it.
        const long steps = run.json["steps"].get<long>(), own = run.json["steps_run"].get<long>();
        fmt::print("{} steps of {:.3g} s in {:.1f} s ({:.2f} M particle-steps/s, {} thread{}){}\n",
                   own, run.json["dt_s"].get<double>(), run.json["wall_s"].get<double>(),
                   run.json["throughput_particle_steps_per_s"].get<double>() / 1e6, c.threads,
                   c.threads == 1 ? "" : "s",
                   own == steps ? std::string()
                                : fmt::format(", after the {} steps of its start", steps - own));
    }
    return flux && !partial ? exit_ok : exit_failure;
}

struct FillCommand {
    pipeline::DemArgs dem;
    std::string save;
    bool json = false, quiet = false;
    CLI::App* cmd = nullptr;
};

int fill_command(const FillCommand& a) {
    if (!a.dem.packing.empty())
        throw UsageError("dem fill makes a packing: --packing is for dem run");
    // What only a discharge uses: refused, not ignored (a packing opens with any aperture).
    for (const char* flag : {"--D", "--discharge-s", "--rate-hz", "--snapshot-hz", "--dump",
                             "--dump-hz", "--no-recycle"})
        if (a.cmd && a.cmd->count(flag))
            throw UsageError(fmt::format(
                "{} is for dem run: a packing is filled with its aperture plugged and has no "
                "discharge (give it to `dem run --packing FILE`, which opens any aperture)",
                flag));
    const auto h = pipeline::save_packing(a.dem, a.save, !a.quiet);
    if (a.json) {
        fmt::print("{}\n", h.dump(2));
    } else {
        fmt::print(
            "saved {} grains ({:.3f} kg, settled after {:.2f} s) to {}: open it with `dem "
            "run --packing {}` and the same grain and silo flags\n",
            h["made_with"]["grains"].get<int>(), h["fill_kg"].get<double>(),
            h["fill_s_simulated"].get<double>(), a.save, a.save);
    }
    return exit_ok;
}

}  // namespace

void register_dem_command(CLI::App& app, Action& action) {
    auto* dem = app.add_subcommand("dem", "the built-in DEM of the silo");
    dem->require_subcommand(1);
    auto a = std::make_shared<DemCommand>();
    auto* r = dem->add_subcommand("run",
                                  "fill a silo (grains rained in, or packed in at once: --fill), "
                                  "open the aperture, discharge; print Q");
    add_dem_options(r, a->dem);
    r->add_option("--out", a->out,
                  "folder for mass_out.csv (t_s,mass_out_kg), run.json and PNG pictures of a "
                  "slice through the axis (slice_opening, slice_mid, slice_end); a run ended by "
                  "Ctrl-C during the discharge writes what it computed into FOLDER.interrupted");
    r->add_option("--packing", a->dem.packing,
                  "open the aperture in this packing (dem fill --save) instead of filling; its "
                  "grains, silo, contact model, fill, seed and step must be this run's");
    r->add_option("--checkpoint", a->checkpoints.file,
                  "write the run's whole state into this file during the discharge (whole: a "
                  "temporary file, fsynced, renamed), removed when the run ends");
    r->add_option("--checkpoint-every-s", a->checkpoints.every_s,
                  "with --checkpoint: at least this often, in seconds of wall time")
        ->capture_default_str();
    r->add_option("--resume", a->checkpoints.resume,
                  "go on from this checkpoint (the run's flags are the checkpoint's; the same "
                  "M(t), bit for bit, as the run without a break)");
    r->add_flag("--json", a->json, "print JSON");
    r->add_flag("--quiet", a->quiet, "no progress bar");
    a->cmd = r;
    r->callback([a, &action] { action = [a] { return run_dem_command(*a); }; });

    auto f = std::make_shared<FillCommand>();
    auto* fc = dem->add_subcommand(
        "fill",
        "fill a silo and let it settle, aperture plugged, and save it as a packing that `dem "
        "run --packing` opens with any aperture");
    add_dem_options(fc, f->dem);
    fc->add_option("--save", f->save, "the packing file to write")->required();
    fc->add_flag("--json", f->json, "print the packing's header as JSON");
    fc->add_flag("--quiet", f->quiet, "no progress bar");
    f->cmd = fc;
    fc->callback([f, &action] { action = [f] { return fill_command(*f); }; });
}

}  // namespace siloflux::app
