// dem run: the mini-DEM of the silo, with M(t) and the fitted Q.
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>

#include "analysis/flux_fit.hpp"
#include "apps/cli.hpp"
#include "config.hpp"
#include "sim/dem/aperture_fields.hpp"
#include "sim/dem/silo.hpp"

namespace siloflux::app {

namespace {

namespace fs = std::filesystem;
using clk = std::chrono::steady_clock;

struct DemArgs {
    double d_mm = 2.0, d_std_mm = 0.0, rho = 2500, D_mm = 10.0, silo_d_mm = 40.0;
    std::optional<int> grains;
    std::optional<double> fill_kg;
    double discharge_s = 2.0, rate_hz = 200, dt = 0, snapshot_hz = 20;
    std::uint64_t seed = 1;
    int threads = 1;
    std::string out;
    bool json = false, no_recycle = false, quiet = false;
    double e = 0.5, E = 1e6, nu = 0.2, mu_s = 0.5, mu_r = 0.01;
};

std::string duration_text(double s) {
    if (!std::isfinite(s) || s < 0) return "?";
    if (s < 60) return fmt::format("{:.0f} s", s);
    return fmt::format("{:.0f} min {:02.0f} s", std::floor(s / 60), std::fmod(s, 60));
}

int run_dem(const DemArgs& a) {
    sim::dem::SiloConfig c;
    c.d_m = a.d_mm / 1000;
    c.d_std_m = a.d_std_mm / 1000;
    c.material.rho = a.rho;
    c.material.e = a.e;
    c.material.E = a.E;
    c.material.nu = a.nu;
    c.material.mu_s = a.mu_s;
    c.material.mu_r = a.mu_r;
    c.D_m = a.D_mm / 1000;
    c.silo_d_m = a.silo_d_mm / 1000;
    c.seed = a.seed;
    c.threads = a.threads;
    c.recycle = !a.no_recycle;
    c.dt = a.dt;
    if (a.grains && a.fill_kg) throw UsageError("give --grains or --fill-kg, not both");
    double m_grain = a.rho * M_PI / 6.0 * std::pow(c.d_m, 3);
    if (a.fill_kg) {
        if (!(*a.fill_kg > 0)) throw UsageError(fmt::format("--fill-kg must be > 0, not {}", *a.fill_kg));
        c.grains = static_cast<int>(std::llround(*a.fill_kg / m_grain));
    } else {
        c.grains = a.grains.value_or(2000);
    }
    if (c.grains < 10) throw UsageError(fmt::format("at least 10 grains, not {}", c.grains));
    if (!(a.discharge_s > 0 && a.discharge_s <= 3600))
        throw UsageError(fmt::format("--discharge-s must be 0 to 3600, not {}", a.discharge_s));
    if (!(a.snapshot_hz >= 1 && a.snapshot_hz <= 2000))
        throw UsageError(fmt::format("--snapshot-hz must be 1 to 2000, not {}", a.snapshot_hz));
    if (!(a.rate_hz >= 100 && a.rate_hz <= 10000))
        throw UsageError(fmt::format("--rate-hz must be 100 to 10000, not {}", a.rate_hz));
    try {
        c.validate();
    } catch (const std::invalid_argument& e) {
        throw UsageError(e.what());
    }
    if (!a.out.empty()) {
        std::error_code ec;
        fs::create_directories(a.out, ec);
        if (ec) throw UsageError(fmt::format("cannot create {}: {}", a.out, ec.message()));
    }
    install_signal_handlers();
    const bool bar = !a.quiet && ::isatty(STDERR_FILENO);
    const auto wall0 = clk::now();
    sim::dem::Silo silo(c);
    auto elapsed = [&] { return std::chrono::duration<double>(clk::now() - wall0).count(); };
    silo.fill([&](double t, int inserted) {
        if (interrupted.load()) throw std::runtime_error("interrupted while filling");
        if (bar) fmt::print(stderr, "\r\033[Kfill: t = {:.2f} s, {}/{} grains in, {:.0f} s", t, inserted, c.grains, elapsed());
    });
    const double fill_wall = elapsed();
    const long fill_ps = silo.particle_steps();
    const double t_open = silo.time();
    sim::dem::ApertureFields fields(c.D_m, c.d_m);
    std::vector<sim::dem::Vec3> sx, sv;
    std::vector<double> sr;
    auto snapshot = [&](double t) {
        silo.snapshot(sx, sv, sr);
        fields.add_snapshot(t, sx, sv, sr);
    };
    auto samples = silo.discharge(a.discharge_s, a.rate_hz, [&](double t, double m) {
        if (interrupted.load()) throw std::runtime_error("interrupted during the discharge");
        if (!bar || std::fmod(t, 0.05) > 1.0 / a.rate_hz) return;
        double w = elapsed() - fill_wall;
        double rate = static_cast<double>(silo.particle_steps() - fill_ps) / std::max(w, 1e-9);
        int filled = static_cast<int>(30 * t / a.discharge_s);
        fmt::print(stderr, "\r\033[K[{}{}] {:.2f}/{:.2f} s  M = {:.3f} kg  {:.2f} M particle-steps/s  left {}",
                   std::string(static_cast<std::size_t>(filled), '#'), std::string(static_cast<std::size_t>(30 - filled), '.'),
                   t, a.discharge_s, m, rate / 1e6, duration_text(w / t * (a.discharge_s - t)));
    }, snapshot, a.snapshot_hz);
    if (bar) fmt::print(stderr, "\n");
    const double wall = elapsed();

    // Q over the steady interval (S.III): 0.5-2.5 kg discharged when the run is big enough,
    // else from 0.3 s after the opening to the end.
    std::vector<double> t, m;
    for (const auto& s : samples) t.push_back(s.t_s), m.push_back(s.mass_out_kg);
    analysis::WindowConfig w;
    w.m_lo_kg = 0.5;
    w.m_hi_kg = 2.5;
    w.t_delay_s = 0.3;
    w.t_len_s = std::max(0.05, a.discharge_s - 0.3 - 2.0 / a.rate_hz);
    w.onset_skip_s = 0.3;
    auto q = analysis::analyse_flux(t, m, 0.0, w, c.recycle ? std::nullopt : std::optional<double>(c.grains * m_grain));
    double ps = static_cast<double>(silo.particle_steps());
    auto f = fields.result(q.t0_s, q.t1_s);
    const double sqrt_gD = std::sqrt(c.g * c.D_m);
    nlohmann::json ap = {
        {"snapshots", f.snapshots},
        {"interval_s", {q.t0_s, q.t1_s}},
        {"phi_A", f.phi_A},
        {"uphi_A_m_s", f.uphi_A},
        {"u_phase_A_m_s", f.u_phase_A},
        {"u_area_A_m_s", f.u_area_A},
        {"u_centre_m_s", f.u_centre},
        {"u_phase_A_over_sqrt_gD", f.u_phase_A / sqrt_gD},
        {"u_centre_over_sqrt_gD", f.u_centre / sqrt_gD},
        {"covariance_error", f.covariance_error},
        {"flux_from_fields_kg_s", f.flux_kg_s(c.material.rho)},
        {"r_m", f.r_m},
        {"phi_r", f.phi_r},
        {"u_r_m_s", f.u_r},
    };
    nlohmann::json j = {
        {"Q_kg_s", q.ok ? nlohmann::json(q.Q_kg_s) : nlohmann::json(nullptr)},
        {"Q_se_kg_s", q.ok ? nlohmann::json(q.Q_se_kg_s) : nlohmann::json(nullptr)},
        {"Q_ci95_kg_s", q.ok ? nlohmann::json(q.Q_ci95_kg_s) : nlohmann::json(nullptr)},
        {"Q_interval_kg_s", q.ok ? nlohmann::json({q.Q_kg_s - q.Q_ci95_kg_s, q.Q_kg_s + q.Q_ci95_kg_s}) : nlohmann::json(nullptr)},
        {"classification", q.classification},
        {"message", q.message},
        {"window", {{"rule", analysis::to_string(q.rule)}, {"t0_s", q.t0_s}, {"t1_s", q.t1_s}, {"m0_kg", q.m0_kg}, {"m1_kg", q.m1_kg}}},
        {"grains", c.grains},
        {"grains_out", silo.grains_out()},
        {"mass_out_kg", silo.mass_out_kg()},
        {"steps", silo.steps()},
        {"dt_s", silo.dt()},
        {"fill_s_simulated", t_open},
        {"wall_s", wall},
        {"wall_fill_s", fill_wall},
        {"particle_steps", silo.particle_steps()},
        {"throughput_particle_steps_per_s", ps / std::max(wall, 1e-9)},
        {"neighbour_builds", silo.neighbour_builds()},
        {"threads", c.threads},
        {"seed", c.seed},
        {"D_over_d", a.D_mm / a.d_mm},
        {"aperture", ap},
        {"params",
         {{"d_mm", a.d_mm}, {"d_std_mm", a.d_std_mm}, {"rho", a.rho}, {"D_mm", a.D_mm}, {"silo_d_mm", a.silo_d_mm},
          {"grains", c.grains}, {"discharge_s", a.discharge_s}, {"seed", a.seed}, {"threads", a.threads},
          {"recycle", c.recycle}, {"e", a.e}, {"E", a.E}, {"nu", a.nu}, {"mu_s", a.mu_s}, {"mu_r", a.mu_r},
          {"dt", silo.dt()}, {"rate_hz", a.rate_hz}, {"siloflux_version", version_string}}},
    };
    if (!a.out.empty()) {
        std::ofstream csv(fs::path(a.out) / "mass_out.csv");
        csv << "t_s,mass_out_kg\n";
        for (const auto& s : samples) csv << fmt::format("{:.6f},{:.9g}\n", s.t_s, s.mass_out_kg);
        std::ofstream js(fs::path(a.out) / "run.json");
        js << j.dump(2) << "\n";
        if (!csv || !js) throw std::runtime_error(fmt::format("cannot write into {}", a.out));
    }
    if (a.json) {
        fmt::print("{}\n", j.dump(2));
    } else {
        fmt::print("{} grains (d = {} mm) through D = {} mm (D/d = {:.1f}), {:.2f} s of discharge: ", c.grains,
                   a.d_mm, a.D_mm, a.D_mm / a.d_mm, a.discharge_s);
        if (q.ok) {
            fmt::print("Q = {:.5f} ± {:.5f} kg/s (95 %: ± {:.5f}; {} window)\n", q.Q_kg_s, q.Q_se_kg_s, q.Q_ci95_kg_s,
                       analysis::to_string(q.rule));
            fmt::print("aperture fields ({} snapshots): <phi>_A = {:.3f}, <u_z>_A = {:.3f} sqrt(gD) (phase average; "
                       "area average of the profile {:.3f}), u_c = {:.3f} sqrt(gD), rho A <u_z phi>_A = {:.5f} kg/s, "
                       "covariance error {:.2f} %\n",
                       f.snapshots, f.phi_A, f.u_phase_A / sqrt_gD, f.u_area_A / sqrt_gD, f.u_centre / sqrt_gD,
                       f.flux_kg_s(c.material.rho), 100 * f.covariance_error);
        }
        else
            fmt::print("no flux: {}\n", q.message);
        fmt::print("{} steps of {:.3g} s in {:.1f} s ({:.2f} M particle-steps/s, {} thread{})\n", silo.steps(), silo.dt(),
                   wall, ps / wall / 1e6, c.threads, c.threads == 1 ? "" : "s");
    }
    return q.ok ? exit_ok : exit_failure;
}

}  // namespace

void register_dem_command(CLI::App& app, Action& action) {
    auto* dem = app.add_subcommand("dem", "the built-in DEM of the silo");
    dem->require_subcommand(1);
    auto a = std::make_shared<DemArgs>();
    auto* r = dem->add_subcommand("run", "fill a silo by raining grains in, open the aperture, discharge; print Q");
    r->add_option("--d", a->d_mm, "grain diameter, mm")->capture_default_str();
    r->add_option("--d-std", a->d_std_mm, "standard deviation of the diameter, mm")->capture_default_str();
    r->add_option("--rho", a->rho, "grain density, kg/m3")->capture_default_str();
    r->add_option("--D", a->D_mm, "aperture diameter, mm")->capture_default_str();
    r->add_option("--silo-d", a->silo_d_mm, "silo inner diameter, mm")->capture_default_str();
    r->add_option("--grains", a->grains, "number of grains (default 2000)");
    r->add_option("--fill-kg", a->fill_kg, "or the mass filled in, kg");
    r->add_option("--discharge-s", a->discharge_s, "simulated seconds of discharge")->capture_default_str();
    r->add_option("--seed", a->seed, "random seed")->capture_default_str();
    r->add_option("--threads", a->threads, "OpenMP threads")->capture_default_str();
    r->add_option("--out", a->out, "folder for mass_out.csv (t_s,mass_out_kg) and run.json");
    r->add_option("--rate-hz", a->rate_hz, "M(t) sampling rate")->capture_default_str();
    r->add_option("--snapshot-hz", a->snapshot_hz, "aperture snapshots per second (the paper: 20)")->capture_default_str();
    r->add_option("--dt", a->dt, "time step, s (default: a tenth of the Rayleigh time)");
    r->add_option("--e", a->e, "coefficient of restitution")->capture_default_str();
    r->add_option("--E", a->E, "Young's modulus, Pa")->capture_default_str();
    r->add_option("--nu", a->nu, "Poisson ratio")->capture_default_str();
    r->add_option("--mu-s", a->mu_s, "sliding friction")->capture_default_str();
    r->add_option("--mu-r", a->mu_r, "rolling friction (CDT)")->capture_default_str();
    r->add_flag("--no-recycle", a->no_recycle, "do not put grains that left back on top");
    r->add_flag("--json", a->json, "print JSON");
    r->add_flag("--quiet", a->quiet, "no progress bar");
    r->callback([a, &action] { action = [a] { return run_dem(*a); }; });
}

}  // namespace siloflux::app
