// liggghts export / import.
#include "apps/liggghts.hpp"

#include <fmt/format.h>
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>

#include <unistd.h>

#include "analysis/flux_fit.hpp"
#include "apps/cli.hpp"
#include "apps/simulation.hpp"
#include "apps/trial_analysis.hpp"
#include "config.hpp"
#include "db/catalog.hpp"
#include "db/trials.hpp"
#include "sim/dem/aperture_fields.hpp"

namespace siloflux::app {

namespace fs = std::filesystem;

namespace {

constexpr const char* manifest_name = "siloflux-export.json";
constexpr const char* mass_name = "mass.txt";
constexpr const char* dump_dir = "aperture";

// LIGGGHTS wants its random seeds to be primes above 10000.
std::uint64_t prime_at_least(std::uint64_t n) {
    auto is_prime = [](std::uint64_t k) {
        if (k < 2) return false;
        for (std::uint64_t p = 2; p * p <= k; ++p)
            if (k % p == 0) return false;
        return true;
    };
    while (!is_prime(n)) ++n;
    return n;
}

void facet(std::ostringstream& o, double ax, double ay, double bx, double by, double cx,
           double cy) {
    o << "  facet normal 0 0 1\n    outer loop\n"
      << fmt::format(
             "      vertex {:.9e} {:.9e} 0\n      vertex {:.9e} {:.9e} 0\n      vertex {:.9e} "
             "{:.9e} 0\n",
             ax, ay, bx, by, cx, cy)
      << "    endloop\n  endfacet\n";
}

}  // namespace

std::string plate_stl(double D_m, double r_out_m, int segments) {
    // Rings spaced geometrically so that each quad is about as wide as it is long: no
    // needle-thin triangles for the mesh's neighbour search.
    std::ostringstream o;
    o << "solid plate\n";
    // The hole is a polygon of the circle's area (its vertices slightly outside the circle).
    const double step = 2 * M_PI / segments;
    const double r_in = D_m / 2 * std::sqrt(step / std::sin(step));
    std::vector<double> rings{r_in};
    while (rings.back() < r_out_m) rings.push_back(std::min(r_out_m, rings.back() * (1 + step)));
    for (std::size_t k = 0; k + 1 < rings.size(); ++k) {
        for (int s = 0; s < segments; ++s) {
            double a0 = s * step, a1 = (s + 1) * step, r0 = rings[k], r1 = rings[k + 1];
            double x00 = r0 * std::cos(a0), y00 = r0 * std::sin(a0), x01 = r0 * std::cos(a1),
                   y01 = r0 * std::sin(a1);
            double x10 = r1 * std::cos(a0), y10 = r1 * std::sin(a0), x11 = r1 * std::cos(a1),
                   y11 = r1 * std::sin(a1);
            facet(o, x00, y00, x10, y10, x11, y11);
            facet(o, x00, y00, x11, y11, x01, y01);
        }
    }
    o << "endsolid plate\n";
    return o.str();
}

std::string plug_stl(double D_m, double overlap_m, int segments) {
    std::ostringstream o;
    o << "solid plug\n";
    const double r = D_m / 2 + overlap_m, step = 2 * M_PI / segments;
    for (int s = 0; s < segments; ++s)
        facet(o, 0, 0, r * std::cos(s * step), r * std::sin(s * step), r * std::cos((s + 1) * step),
              r * std::sin((s + 1) * step));
    o << "endsolid plug\n";
    return o.str();
}

LiggghtsDeck make_liggghts_deck(const DemArgs& a, double fill_s) {
    auto c = a.config();  // validated, as for `dem run`
    if (!(fill_s > 0 && fill_s <= 60))
        throw UsageError(fmt::format("--fill-s must be 0 to 60 s, not {}", fill_s));
    const double dt = c.dt > 0 ? c.dt : c.safe_dt();
    const double R = c.silo_d_m / 2, d = c.d_m, rmax = c.max_radius();
    // The grains start at random in a tall cylinder above the base (about 20 % solid, so that
    // the packing's insertion succeeds) and rain down, as from the lab's funnel.
    const auto ins = c.pack_region();  // as the mini-DEM's --fill pack
    const double z_top = ins.z1 + 2 * d, z_bottom = -4 * d;
    const double z_exit = c.exit_z();  // the mini-DEM's; above z_bottom, since r_max < d
    const long fill_steps = std::lround(fill_s / dt);
    const long discharge_steps = std::lround(a.discharge_s / dt);
    const long print_every = std::max(1L, std::lround(1.0 / (a.rate_hz * dt)));
    const long dump_every = std::max(1L, std::lround(1.0 / (a.snapshot_hz * dt)));
    const long open_step = 1 + fill_steps;  // `run 1` inserts; then the fill
    const double puck = rmax + d / 10;      // dumps keep the grains that can reach the puck

    // The size distribution: 7 classes at mu + k sigma / 2 (k = -3..3), number-weighted by
    // the normal density, or one class.
    std::vector<std::pair<double, double>> classes;  // radius, number weight
    if (c.d_std_m > 0) {
        double sum = 0;
        for (int k = -3; k <= 3; ++k) {
            double z = 0.5 * k, w = std::exp(-0.5 * z * z);
            classes.emplace_back((d + z * c.d_std_m) / 2, w);
            sum += w;
        }
        for (auto& cl : classes) cl.second /= sum;
    } else {
        classes.emplace_back(d / 2, 1.0);
    }
    std::uint64_t seed = prime_at_least(10007 + 1000 * (c.seed % 100000));
    auto next_seed = [&] {
        seed = prime_at_least(seed + 1);
        return seed;
    };

    std::string in;
    auto line = [&](const std::string& s) { in += s + "\n"; };
    line(
        fmt::format("# LIGGGHTS deck written by siloflux {}: a flat-bottomed silo (D_cyl = {:g} "
                    "mm) with a circular",
                    version_string, a.silo_d_mm));
    line(
        fmt::format("# aperture (D = {:g} mm), {} grains of d = {:g} mm (sd {:g} mm), "
                    "Hertz-Mindlin with CDT rolling friction.",
                    a.D_mm, c.grains, a.d_mm, a.d_std_mm));
    line("# Run:  liggghts -in in.silo    (or mpirun -np N liggghts -in in.silo)");
    line("# Then: siloflux liggghts import <this folder> --db FILE");
    line("");
    line("atom_style      granular");
    line("atom_modify     map array");
    line("boundary        f f f");
    line("newton          off");
    line("soft_particles  yes  # E below 5 MPa in SI units");
    line("communicate     single vel yes");
    line("units           si");
    line("");
    line(fmt::format(
        "region          domain block {:.9g} {:.9g} {:.9g} {:.9g} {:.9g} {:.9g} units box",
        -R - 3 * d, R + 3 * d, -R - 3 * d, R + 3 * d, z_bottom, z_top));
    line("create_box      1 domain");
    line(fmt::format("neighbor        {:.9g} bin", c.skin_d * d));
    line("neigh_modify    delay 0");
    line("");
    line(fmt::format("fix m1 all property/global youngsModulus peratomtype {:.9g}", c.material.E));
    line(fmt::format("fix m2 all property/global poissonsRatio peratomtype {:.9g}", c.material.nu));
    line(fmt::format("fix m3 all property/global coefficientRestitution peratomtypepair 1 {:.9g}",
                     c.material.e));
    line(fmt::format("fix m4 all property/global coefficientFriction peratomtypepair 1 {:.9g}",
                     c.material.mu_s));
    line(fmt::format(
        "fix m5 all property/global coefficientRollingFriction peratomtypepair 1 {:.9g}",
        c.material.mu_r));
    line("");
    line("pair_style      gran model hertz tangential history rolling_friction cdt");
    line("pair_coeff      * *");
    line(fmt::format("timestep        {:.9g}", dt));
    line(fmt::format("fix gravity all gravity {:.9g} vector 0.0 0.0 -1.0", c.g));
    line("");
    line(
        "# Walls: the cylinder (a primitive), the base plate with its hole and the plug (STL "
        "meshes).");
    line(
        fmt::format("fix cylinder all wall/gran model hertz tangential history rolling_friction "
                    "cdt primitive type 1 "
                    "zcylinder {:.9g} 0.0 0.0",
                    R));
    line("fix plate all mesh/surface file plate.stl type 1");
    line("fix plug all mesh/surface file plug.stl type 1");
    line(
        "# LIGGGHTS takes one mesh wall fix: plate and plug together, then the plate alone after "
        "the opening.");
    line(
        "fix mesh_walls all wall/gran model hertz tangential history rolling_friction cdt mesh "
        "n_meshes 2 meshes plate plug");
    line("");
    for (std::size_t k = 0; k < classes.size(); ++k)
        line(
            fmt::format("fix pts{} all particletemplate/sphere {} atom_type 1 density constant "
                        "{:.9g} radius constant {:.9g}",
                        k + 1, next_seed(), c.material.rho, classes[k].first));
    std::string dist = fmt::format("fix pdd all particledistribution/discrete/numberbased {} {}",
                                   next_seed(), classes.size());
    for (std::size_t k = 0; k < classes.size(); ++k)
        dist += fmt::format(" pts{} {:.9g}", k + 1, classes[k].second);
    line(dist);
    line(fmt::format("region fill_region cylinder z 0.0 0.0 {:.9g} {:.9g} {:.9g} units box", ins.r,
                     ins.z0, ins.z1));
    line(
        fmt::format("fix insert all insert/pack seed {} distributiontemplate pdd maxattempt 1000 "
                    "insert_every once "
                    "overlapcheck yes all_in yes vel constant 0.0 0.0 0.0 region fill_region "
                    "particles_in_region {}",
                    next_seed(), c.grains));
    line("fix integrate all nve/sphere");
    line("fix ts all check/timestep/gran 1000 0.2 0.2");
    line("");
    line("compute rke all erotate/sphere");
    line("thermo_style    custom step atoms ke c_rke f_ts[1] f_ts[2]");
    line("thermo          2000");
    line(
        "thermo_modify   lost ignore norm no  # grains that left fall out of the box and are "
        "dropped");
    line("");
    line("# Fill: insert, then let the grains rain down and settle on the plugged base.");
    line("run 1");
    line("unfix insert");
    line(fmt::format("run {}", fill_steps));
    line("");
    line(fmt::format("# Open (step {}) and discharge for {:g} s.", open_step, a.discharge_s));
    line("unfix mesh_walls");
    line("unfix plug");
    line(
        "fix mesh_walls all wall/gran model hertz tangential history rolling_friction cdt mesh "
        "n_meshes 1 meshes plate");
    // A grain has left when its centre passes the mini-DEM's exit plane, two of the largest
    // diameters below the plate (Silo), not the plate itself: the grains take about 10 ms from one
    // to the other, and over a window where the flux falls as the column drains, a 10 ms lag
    // changes the fitted slope by up to 1 % (at D/d 7 in a 30 mm silo of 4000 grains: 0.8 %).
    line(fmt::format("region in_silo cylinder z 0.0 0.0 {:.9g} {:.9g} {:.9g} units box", R + d,
                     z_exit, z_top));
    line("variable s equal step");
    line("variable m_silo equal mass(all,in_silo)");
    line(
        fmt::format("fix mass_out all print {} \"${{s}} ${{m_silo}}\" file {} screen no title \"# "
                    "step mass_in_silo_kg\"",
                    print_every, mass_name));
    line(fmt::format("dump aperture all custom {} {}/dump.*.txt id x y z vx vy vz radius",
                     dump_every, dump_dir));
    line(fmt::format("dump_modify aperture thresh z > {:.9g} thresh z < {:.9g}", -puck, puck));
    line(fmt::format("run {}", discharge_steps));

    LiggghtsDeck deck;
    deck.files.emplace_back("in.silo", in);
    deck.files.emplace_back("plate.stl", plate_stl(c.D_m, R + 2 * d, 64));
    deck.files.emplace_back("plug.stl", plug_stl(c.D_m, 2 * d, 64));
    nlohmann::json scenario = a.to_json();
    scenario["model"] = "liggghts";
    // The deck always fills as `dem run --fill pack --fall-s <fill_s>` does.
    scenario["fill"] = "pack";
    scenario["fall-s"] = fill_s;
    deck.manifest = {
        {"siloflux_export", 1},
        {"siloflux_version", version_string},
        {"scenario", scenario},
        {"dt_s", dt},
        {"open_step", open_step},
        {"fill_s", fill_s},
        {"print_every", print_every},
        {"dump_every", dump_every},
        {"mass_file", mass_name},
        {"dump_dir", dump_dir},
        {"grains", c.grains},
        {"exit_plane_z_m", z_exit},
        {"hole_polygon",
         {{"segments", 64},
          {"vertex_radius_over_D2", std::sqrt((2 * M_PI / 64) / std::sin(2 * M_PI / 64))}}}};
    return deck;
}

namespace {

struct ExportArgs {
    std::string scenario, dir;
    double fill_s = 1.5;
    bool force = false;
};

nlohmann::json read_json_file(const std::string& path, const char* what) {
    std::ifstream f(path);
    if (!f) throw UsageError(fmt::format("cannot read the {} {}", what, path));
    try {
        return nlohmann::json::parse(f);
    } catch (const nlohmann::json::parse_error& e) {
        throw UsageError(fmt::format("{} is not valid JSON: {}", path, e.what()));
    }
}

int run_export(const ExportArgs& x) {
    DemArgs a;
    a.from_json(read_json_file(x.scenario, "scenario"), x.scenario);
    auto deck = make_liggghts_deck(a, x.fill_s);
    std::error_code ec;
    if (fs::exists(x.dir, ec) && !fs::is_empty(x.dir, ec) && !x.force)
        throw UsageError(
            fmt::format("{} exists and is not empty (--force to write into it)", x.dir));
    // Written into a sibling folder first, then moved into place: never a half-written deck.
    fs::path target(x.dir), tmp = target;
    tmp += fmt::format(".siloflux-tmp-{}", ::getpid());
    fs::remove_all(tmp, ec);
    fs::create_directories(tmp / dump_dir, ec);
    if (ec)
        throw std::runtime_error(fmt::format("cannot create {}: {}", tmp.string(), ec.message()));
    try {
        for (const auto& [name, text] : deck.files) {
            std::ofstream f(tmp / name);
            f << text;
            if (!f) throw std::runtime_error(fmt::format("cannot write {}", (tmp / name).string()));
        }
        std::ofstream m(tmp / manifest_name);
        m << deck.manifest.dump(2) << "\n";
        if (!m)
            throw std::runtime_error(
                fmt::format("cannot write {}", (tmp / manifest_name).string()));
        m.close();
        if (fs::exists(target)) {
            for (const auto& e : fs::directory_iterator(tmp)) {
                fs::remove_all(target / e.path().filename());
                fs::rename(e.path(), target / e.path().filename());
            }
            fs::remove_all(tmp);
        } else {
            fs::rename(tmp, target);
        }
    } catch (...) {
        fs::remove_all(tmp, ec);
        throw;
    }
    fmt::print("wrote a LIGGGHTS deck for {} grains (D = {:g} mm, d = {:g} mm) to {}/\n",
               deck.manifest["grains"].get<int>(), a.D_mm, a.d_mm, x.dir);
    if (!a.no_recycle)
        fmt::print(
            "note: LIGGGHTS does not recycle grains; the discharge lasts as long as the fill of {} "
            "grains does\n",
            deck.manifest["grains"].get<int>());
    if (a.fill != "pack")
        fmt::print(
            "note: the deck inserts all the grains at once and lets them fall for {:g} s, as `dem "
            "run --fill pack "
            "--fall-s {:g}` does; it does not rain them in layer by layer (its manifest says "
            "\"fill\": \"pack\")\n",
            x.fill_s, x.fill_s);
    fmt::print(
        "run it with:  cd {} && liggghts -in in.silo   (or mpirun -np N liggghts -in in.silo)\n",
        x.dir);
    fmt::print("then:         siloflux liggghts import {} --db FILE\n", x.dir);
    return exit_ok;
}

struct ImportArgs {
    std::string dir, db, grain, aperture, silo;
    bool json = false;
};

struct Snapshot {
    long step = 0;
    std::vector<sim::dem::Vec3> x, v;
    std::vector<double> r;
};

// A LAMMPS-style text dump: ITEM: TIMESTEP / NUMBER OF ATOMS / BOX BOUNDS / ATOMS id x y z ...
Snapshot read_dump(const fs::path& p) {
    std::ifstream f(p);
    if (!f) throw UsageError(fmt::format("cannot read {}", p.string()));
    Snapshot s;
    std::string line;
    long n = -1;
    int lineno = 0;
    std::map<std::string, int> col;
    auto bad = [&](const std::string& why) {
        return UsageError(fmt::format("{}:{}: {}", p.string(), lineno, why));
    };
    while (std::getline(f, line)) {
        ++lineno;
        if (line.rfind("ITEM: TIMESTEP", 0) == 0) {
            if (!std::getline(f, line)) throw bad("no timestep after ITEM: TIMESTEP");
            ++lineno;
            try {
                s.step = std::stol(line);
            } catch (...) {
                throw bad(fmt::format("not a timestep: '{}'", line));
            }
        } else if (line.rfind("ITEM: NUMBER OF ATOMS", 0) == 0) {
            if (!std::getline(f, line)) throw bad("no count after ITEM: NUMBER OF ATOMS");
            ++lineno;
            try {
                n = std::stol(line);
            } catch (...) {
                throw bad(fmt::format("not a count: '{}'", line));
            }
        } else if (line.rfind("ITEM: ATOMS", 0) == 0) {
            std::istringstream h(line.substr(11));
            std::string name;
            int k = 0;
            while (h >> name) col[name] = k++;
            for (const char* need : {"x", "y", "z", "vx", "vy", "vz", "radius"})
                if (!col.count(need)) throw bad(fmt::format("the dump has no '{}' column", need));
            if (n < 0) throw bad("ITEM: ATOMS before ITEM: NUMBER OF ATOMS");
            std::vector<double> vals(static_cast<std::size_t>(k));
            for (long i = 0; i < n; ++i) {
                if (!std::getline(f, line))
                    throw bad(fmt::format("{} atoms announced, {} found", n, i));
                ++lineno;
                std::istringstream r(line);
                for (auto& v : vals)
                    if (!(r >> v) || !std::isfinite(v))
                        throw bad(fmt::format("not {} numbers: '{}'", k, line));
                s.x.push_back({vals[static_cast<std::size_t>(col["x"])],
                               vals[static_cast<std::size_t>(col["y"])],
                               vals[static_cast<std::size_t>(col["z"])]});
                s.v.push_back({vals[static_cast<std::size_t>(col["vx"])],
                               vals[static_cast<std::size_t>(col["vy"])],
                               vals[static_cast<std::size_t>(col["vz"])]});
                s.r.push_back(vals[static_cast<std::size_t>(col["radius"])]);
            }
        }
    }
    if (n < 0)
        throw UsageError(
            fmt::format("{}: not a LIGGGHTS dump (no ITEM: NUMBER OF ATOMS)", p.string()));
    return s;
}

int run_import(const ImportArgs& x) {
    const fs::path dir(x.dir);
    auto manifest = read_json_file((dir / manifest_name).string(),
                                   "export manifest (is this a siloflux liggghts export?)");
    auto get = [&](const char* k) -> const nlohmann::json& {
        if (!manifest.contains(k))
            throw UsageError(fmt::format("{}: no '{}'", (dir / manifest_name).string(), k));
        return manifest[k];
    };
    DemArgs a;
    a.from_json(get("scenario"), (dir / manifest_name).string());
    auto cfg = a.config();
    // The manifest is a file that can be edited or damaged: each value is checked for its type
    // and range before it is converted.
    auto bad_value = [&](const char* k, const char* what) {
        return UsageError(fmt::format("{}: '{}' must be {}, not {}", (dir / manifest_name).string(),
                                      k, what, get(k).dump()));
    };
    auto text = [&](const char* k) {
        if (!get(k).is_string()) throw bad_value(k, "a file name");
        return get(k).get<std::string>();
    };
    const auto& dt_j = get("dt_s");
    if (!dt_j.is_number() || !(dt_j.get<double>() > 0 && dt_j.get<double>() < 1))
        throw bad_value("dt_s", "a time step in s, 0 to 1");
    const double dt = dt_j.get<double>();
    const auto& open_j = get("open_step");
    if (!open_j.is_number_integer() || open_j.get<long long>() < 0 ||
        open_j.get<long long>() > (1LL << 53))
        throw bad_value("open_step", "a whole number of steps, 0 to 2^53");
    const long open_step = static_cast<long>(open_j.get<long long>());

    // M(t): the mass in the silo, printed by the deck after the opening; M_out = M(open) - M(t).
    const fs::path mass_path = dir / text("mass_file");
    std::ifstream mf(mass_path);
    if (!mf)
        throw UsageError(
            fmt::format("{} is missing: has LIGGGHTS run the deck (liggghts -in in.silo)?",
                        mass_path.string()));
    std::vector<double> t, m;
    std::vector<std::string> raw;
    std::string line;
    int lineno = 0;
    double m_open = NAN;
    while (std::getline(mf, line)) {
        ++lineno;
        if (line.empty() || line[0] == '#') continue;
        std::istringstream r(line);
        double step = 0, mass = 0;
        std::string extra;
        if (!(r >> step >> mass) || (r >> extra) || !std::isfinite(mass) || mass < 0)
            throw UsageError(fmt::format("{}:{}: expected 'step mass_kg', not '{}'",
                                         mass_path.string(), lineno, line));
        double ts = (step - static_cast<double>(open_step)) * dt;
        if (!t.empty() && ts <= t.back())
            throw UsageError(fmt::format("{}:{}: the time goes backwards (step {})",
                                         mass_path.string(), lineno, step));
        if (std::isnan(m_open)) m_open = mass;
        t.push_back(ts);
        m.push_back(m_open - mass);
        raw.push_back(line);
    }
    if (t.size() < 10)
        throw UsageError(fmt::format("{} has {} rows: the run did not get far (at least 10 needed)",
                                     mass_path.string(), t.size()));

    // The aperture fields from the dumps.
    sim::dem::ApertureFields fields(cfg.D_m, cfg.d_m);
    int snapshots = 0;
    const fs::path dumps = dir / text("dump_dir");
    std::vector<fs::path> files;
    std::error_code ec;
    if (fs::is_directory(dumps, ec))
        for (const auto& e : fs::directory_iterator(dumps)) files.push_back(e.path());
    std::sort(files.begin(), files.end());
    for (const auto& p : files) {
        auto s = read_dump(p);
        fields.add_snapshot((static_cast<double>(s.step) - static_cast<double>(open_step)) * dt,
                            s.x, s.v, s.r);
        ++snapshots;
    }

    // The DEM's own Q over its steady interval, as for the mini-DEM.
    auto w = dem_window(a.discharge_s, a.rate_hz);
    auto q = analysis::analyse_flux(t, m, 0.0, w, std::optional<double>(m_open));
    auto f = fields.result(q.t0_s, q.t1_s);
    const double sqrt_gD = std::sqrt(cfg.g * cfg.D_m);
    nlohmann::json dem = {
        {"engine", "liggghts"},
        {"Q_kg_s", q.ok ? nlohmann::json(q.Q_kg_s) : nlohmann::json(nullptr)},
        {"Q_se_kg_s", q.ok ? nlohmann::json(q.Q_se_kg_s) : nlohmann::json(nullptr)},
        {"classification", q.classification},
        {"message", q.message},
        {"window", {{"rule", analysis::to_string(q.rule)}, {"t0_s", q.t0_s}, {"t1_s", q.t1_s}}},
        {"mass_in_silo_at_opening_kg", m_open},
        {"mass_out_kg", m.back()},
        {"D_over_d", a.D_mm / a.d_mm},
        {"aperture",
         {{"snapshots", f.snapshots},
          {"phi_A", f.phi_A},
          {"uphi_A_m_s", f.uphi_A},
          {"u_phase_A_m_s", f.u_phase_A},
          {"u_centre_m_s", f.u_centre},
          {"u_phase_A_over_sqrt_gD", f.u_phase_A / sqrt_gD},
          {"flux_from_fields_kg_s", f.flux_kg_s(cfg.material.rho)},
          {"r_m", f.r_m},
          {"phi_r", f.phi_r},
          {"u_r_m_s", f.u_r}}},
        {"manifest", manifest},
    };

    // The trial: M_out(t) in grams as samples (source liggghts), in one transaction.
    db::TrialStart s;
    resolve_run_catalog(x.db, a, x.grain, x.aperture, x.silo, s);  // before anything is written
    db::Database d(x.db, db::OpenMode::create, db::Durability::normal);
    s.source = "liggghts";
    s.seed = static_cast<std::int64_t>(a.seed);
    auto scenario = get("scenario");
    if (scenario.is_object()) scenario["analysis_window"] = window_json(w);  // its own window
    s.scenario_json = scenario.dump();
    s.command = command_line;
    s.notes = fmt::format("LIGGGHTS run imported from {}", fs::absolute(dir).string());
    s.settings_json = nlohmann::json{
        {"imported_from", fs::absolute(dir).string()},
        {"format",
         "liggghts"}}.dump();
    s.fill_kg = m_open;
    std::int64_t id = 0;
    try {
        db::TrialWriter wr(d, s, std::chrono::hours(24));
        id = wr.id();
        const double wall0 = db::unix_now_s();
        for (std::size_t i = 0; i < t.size(); ++i)
            wr.add_sample({static_cast<std::int64_t>(i), t[i] - t.front(), wall0 + t[i] - t.front(),
                           m[i] * 1000.0, "g", true, raw[i]});
        wr.add_event(0.0, "aperture_opened", "the deck's opening step");
        wr.finish({"complete", "imported from LIGGGHTS", static_cast<std::int64_t>(t.size()), 0});
        store_dem_record(d, id, get("scenario"), dem);
    } catch (...) {
        discard_trial(d, id);
        throw;
    }
    auto an = analyse_trial(d, std::to_string(id), w);
    store_analysis(d, an);
    nlohmann::json out = {{"trial_id", id},
                          {"samples", t.size()},
                          {"snapshots", snapshots},
                          {"dem", dem},
                          {"trial", an.json()}};
    if (x.json) {
        fmt::print("{}\n", out.dump(2));
    } else {
        fmt::print(
            "trial {} (source liggghts): {} samples of M_out(t) over {:.2f} s, {} aperture "
            "snapshots\n",
            id, t.size(), t.back() - t.front(), snapshots);
        if (an.flux.ok)
            fmt::print(
                "Q = {:.5f} ± {:.5f} kg/s ({} window); phi_A = {:.3f}, flux from the fields {:.5f} "
                "kg/s\n",
                an.flux.Q_kg_s, an.flux.Q_se_kg_s, analysis::to_string(an.flux.rule), f.phi_A,
                f.flux_kg_s(cfg.material.rho));
        else
            fmt::print("no flux: {}\n", an.flux.message);
    }
    return exit_ok;
}

}  // namespace

void register_liggghts_command(CLI::App& app, Action& action) {
    auto* l = app.add_subcommand(
        "liggghts", "runs beyond one machine: write a LIGGGHTS deck, import its results");
    l->require_subcommand(1);
    auto x = std::make_shared<ExportArgs>();
    auto* e =
        l->add_subcommand("export", "write a LIGGGHTS deck (in.silo, STL meshes) for a scenario");
    e->add_option("scenario", x->scenario,
                  "scenario JSON: the `dem run` flags as keys (docs/simulation.md)")
        ->required();
    e->add_option("dir", x->dir, "folder to write the deck into")->required();
    e->add_option("--fill-s", x->fill_s, "simulated seconds for the grains to rain in and settle")
        ->capture_default_str();
    e->add_flag("--force", x->force, "write into a folder that is not empty");
    e->callback([x, &action] { action = [x] { return run_export(*x); }; });
    auto i = std::make_shared<ImportArgs>();
    auto* im = l->add_subcommand(
        "import", "store a finished LIGGGHTS run of an exported deck as a trial (source liggghts)");
    im->add_option("dir", i->dir, "the deck's folder, after `liggghts -in in.silo`")->required();
    add_db_option(im, i->db);
    im->add_option("--grain", i->grain, "catalog grain (its d must match the run's)");
    im->add_option("--aperture", i->aperture, "catalog aperture (its D must match the run's)");
    im->add_option("--silo", i->silo, "catalog silo");
    im->add_flag("--json", i->json, "print JSON");
    im->callback([i, &action] { action = [i] { return run_import(*i); }; });
}

}  // namespace siloflux::app
