// The LIGGGHTS deck (in.silo and its STL meshes) for the mini-DEM's silo, and the readers of a
// finished run's files: the mass printed after the opening and the aperture dumps.
#include "sim/liggghts.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <sstream>

#include "config.hpp"

namespace siloflux::sim::liggghts {

namespace fs = std::filesystem;

namespace {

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

Deck make_deck(const dem::SiloConfig& c, const DeckRun& run, nlohmann::json scenario) {
    const double fill_s = run.fill_s;
    const double dt = c.dt > 0 ? c.dt : c.safe_dt();
    const double R = c.silo_d_m / 2, d = c.d_m, rmax = c.max_radius();
    // The grains start at random in a tall cylinder above the base (about 20 % solid, so that
    // the packing's insertion succeeds) and rain down, as from the lab's funnel.
    const auto ins = c.pack_region();  // as the mini-DEM's --fill pack
    const double z_top = ins.z1 + 2 * d, z_bottom = -4 * d;
    const double z_exit = c.exit_z();  // the mini-DEM's; above z_bottom, since r_max < d
    const long fill_steps = std::lround(fill_s / dt);
    const long discharge_steps = std::lround(run.discharge_s / dt);
    const long print_every = std::max(1L, std::lround(1.0 / (run.rate_hz * dt)));
    const long dump_every = std::max(1L, std::lround(1.0 / (run.snapshot_hz * dt)));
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
    std::string* to = &in;  // the deck being written: in.silo, then in.resume
    auto line = [&](const std::string& s) { *to += s + "\n"; };
    line(
        fmt::format("# LIGGGHTS deck written by siloflux {}: a flat-bottomed silo (D_cyl = {:g} "
                    "mm) with a circular",
                    version_string, c.silo_d_m * 1e3));
    line(
        fmt::format("# aperture (D = {:g} mm), {} grains of d = {:g} mm (sd {:g} mm), "
                    "Hertz-Mindlin with CDT rolling friction.",
                    c.D_m * 1e3, c.grains, c.d_m * 1e3, c.d_std_m * 1e3));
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
    // The contact model, the step and gravity: the same in in.silo and in.resume.
    auto physics = [&] {
        line(fmt::format("neighbor        {:.9g} bin", c.skin_d * d));
        line("neigh_modify    delay 0");
        line("");
        line(fmt::format("fix m1 all property/global youngsModulus peratomtype {:.9g}",
                         c.material.E));
        line(fmt::format("fix m2 all property/global poissonsRatio peratomtype {:.9g}",
                         c.material.nu));
        line(fmt::format(
            "fix m3 all property/global coefficientRestitution peratomtypepair 1 {:.9g}",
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
    };
    physics();
    line(
        "# Walls: the cylinder (a primitive), the base plate with its hole and the plug (STL "
        "meshes).");
    const std::string cylinder = fmt::format(
        "fix cylinder all wall/gran model hertz tangential history rolling_friction "
        "cdt primitive type 1 "
        "zcylinder {:.9g} 0.0 0.0",
        R);
    line(cylinder);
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
    auto integration = [&] {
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
    };
    integration();
    line("# Fill: insert, then let the grains rain down and settle on the plugged base.");
    line("run 1");
    line("unfix insert");
    line(fmt::format("run {}", fill_steps));
    line("");
    line(fmt::format("# Open (step {}) and discharge for {:g} s.", open_step, run.discharge_s));
    line("unfix mesh_walls");
    line("unfix plug");
    const std::string plate_walls =
        "fix mesh_walls all wall/gran model hertz tangential history rolling_friction cdt mesh "
        "n_meshes 1 meshes plate";
    line(plate_walls);
    // What the discharge writes: M(t) into `mass_file`, the aperture dumps, the grains' frames,
    // and a restart file every `restart_every` steps.
    long grains_every = 0;
    if (run.grains_dump_hz > 0)
        grains_every = std::max(1L, std::lround(1.0 / (run.grains_dump_hz * dt)));
    // About a hundredth of the discharge between restart files (at least 1000 steps): a run cut
    // off loses at most that when it resumes.
    const long restart_every = std::max(1000L, discharge_steps / 100);
    auto outputs = [&](const char* mass_file) {
        // A grain has left when its centre passes the mini-DEM's exit plane, two of the largest
        // diameters below the plate (Silo), not the plate itself: the grains take about 10 ms
        // from one to the other, and over a window where the flux falls as the column drains,
        // a 10 ms lag changes the fitted slope by up to 1 % (at D/d 7 in a 30 mm silo of 4000
        // grains: 0.8 %).
        line(fmt::format("region in_silo cylinder z 0.0 0.0 {:.9g} {:.9g} {:.9g} units box", R + d,
                         z_exit, z_top));
        line("variable s equal step");
        line("variable m_silo equal mass(all,in_silo)");
        line(fmt::format(
            "fix mass_out all print {} \"${{s}} ${{m_silo}}\" file {} screen no title \"# "
            "step mass_in_silo_kg\"",
            print_every, mass_file));
        line(fmt::format("dump aperture all custom {} {}/dump.*.txt id x y z vx vy vz radius",
                         dump_every, dump_dir));
        line(fmt::format("dump_modify aperture thresh z > {:.9g} thresh z < {:.9g}", -puck, puck));
        // The same arrays as `dem run --dump` (LIGGGHTS names the radius "radius" and the
        // velocity "v"); ParaView takes grains_*.vtp as one time series by their numbers.
        if (grains_every > 0)
            line(fmt::format(
                "dump grains all custom/vtk {} {}/grains_*.vtp id x y z vx vy vz radius",
                grains_every, grains_dump_dir));
        line(fmt::format("restart {} {}/silo.*.restart", restart_every, restart_dir));
    };
    outputs(mass_name);
    // The slices for the pictures: every grain within a radius of the plane y = 0, at the
    // opening, after half the discharge's steps and at the end (the run in two halves: the
    // same steps, a neighbour-list rebuild between them).
    auto slice_command = [&](const char* name) {
        return fmt::format(
            "write_dump all custom {}/slice_{}.txt id x y z vx vy vz radius modify "
            "thresh y > {:.9g} thresh y < {:.9g}",
            slices_dir, name, -rmax, rmax);
    };
    const long first_half = discharge_steps / 2;
    const long mid_step = open_step + first_half, end_step = open_step + discharge_steps;
    line(slice_command(slice_names[0]));
    line(fmt::format("run {}", first_half));
    line(slice_command(slice_names[1]));
    line(fmt::format("run {}", discharge_steps - first_half));
    line(slice_command(slice_names[2]));

    // in.resume: the discharge again from a restart file (-var restart_file FILE), to the same
    // last step, its M(t) into mass_resume_name (the jobs put it after the rows of mass.txt up
    // to the restart's step). The restart file holds the grains, their contacts and the fixes'
    // state; the settings, the walls as they are after the opening and the outputs are given
    // again. (A restart file is only written in the discharge: a run cut off in its fill starts
    // again.)
    std::string resume;
    to = &resume;
    line(
        fmt::format("# LIGGGHTS deck written by siloflux {}: the discharge of in.silo resumed "
                    "from a restart file,",
                    version_string));
    line("# to its last step (" + std::to_string(end_step) + ").");
    line(fmt::format("# Run:  liggghts -in {} -var restart_file {}/silo.<step>.restart",
                     resume_deck_name, restart_dir));
    line("# (the Slurm job and run-local.sh do this themselves when they find a restart file)");
    line("");
    line("atom_modify     map array");
    line("soft_particles  yes");
    line("read_restart    ${restart_file}");
    line("newton          off  # (not kept by the restart file)");
    line("communicate     single vel yes");
    physics();
    line(cylinder);
    line("fix plate all mesh/surface file plate.stl type 1");
    line(plate_walls);
    integration();
    outputs(mass_resume_name);
    line("variable now equal step");
    line(fmt::format("if \"${{now}} <= {0}\" then \"run {0} upto\" \"{1}\"", mid_step,
                     slice_command(slice_names[1])));
    line(fmt::format("run {} upto", end_step));
    line(slice_command(slice_names[2]));

    Deck deck;
    deck.folders = {dump_dir, slices_dir, restart_dir};
    if (grains_every > 0) deck.folders.emplace_back(grains_dump_dir);
    deck.files.emplace_back("in.silo", in);
    deck.files.emplace_back(resume_deck_name, resume);
    deck.files.emplace_back("plate.stl", plate_stl(c.D_m, R + 2 * d, 64));
    deck.files.emplace_back("plug.stl", plug_stl(c.D_m, 2 * d, 64));
    scenario["model"] = "liggghts";
    // The deck always fills as `dem run --fill pack --fall-s <fill_s>` does.
    scenario["fill"] = dem::to_string(dem::SiloConfig::FillMode::pack);
    scenario["fall-s"] = fill_s;
    // Grains that leave through the aperture are deleted, never put back on top.
    scenario["no-recycle"] = true;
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
        {"slices_dir", slices_dir},
        {"restart",
         {{"dir", restart_dir},
          {"every", restart_every},
          {"deck", resume_deck_name},
          {"mass_file", mass_resume_name},
          {"last_step", end_step}}},
        {"grains_dump", grains_every > 0
                            ? nlohmann::json{{"dir", grains_dump_dir}, {"every", grains_every}}
                            : nlohmann::json(nullptr)},
        {"grains", c.grains},
        {"exit_plane_z_m", z_exit},
        {"hole_polygon",
         {{"segments", 64},
          {"vertex_radius_over_D2", std::sqrt((2 * M_PI / 64) / std::sin(2 * M_PI / 64))}}}};
    return deck;
}

MassSeries read_mass_file(const fs::path& path, long open_step, double dt) {
    std::ifstream mf(path, std::ios::binary);
    if (!mf)
        throw BadFile(fmt::format(
            "{} is missing: has LIGGGHTS run the deck (liggghts -in in.silo)?", path.string()));
    const std::string text((std::istreambuf_iterator<char>(mf)), std::istreambuf_iterator<char>());
    MassSeries out;
    std::size_t at = 0;
    int lineno = 0;
    while (at < text.size()) {
        const auto end = text.find('\n', at);
        const bool ended = end != std::string::npos;
        std::string line = text.substr(at, ended ? end - at : std::string::npos);
        at = ended ? end + 1 : text.size();
        ++lineno;
        if (!line.empty() && line.back() == '\r') line.pop_back();
        if (line.empty() || line[0] == '#') continue;
        std::istringstream r(line);
        double step = 0, mass = 0;
        std::string extra;
        std::istringstream words(line);
        int fields = 0;
        for (std::string w; words >> w;) ++fields;
        const bool two = static_cast<bool>(r >> step >> mass);
        const bool last = at >= text.size();
        if (last && (!ended || fields < 2)) {  // cut while being written: never a row
            out.torn_last_line = line;
            break;
        }
        if (!two || (r >> extra) || !std::isfinite(mass) || mass < 0)
            throw BadFile(fmt::format("{}:{}: expected 'step mass_kg', not '{}'", path.string(),
                                      lineno, line));
        double ts = (step - static_cast<double>(open_step)) * dt;
        if (!out.t_s.empty() && ts <= out.t_s.back())
            throw BadFile(fmt::format("{}:{}: the time goes backwards (step {})", path.string(),
                                      lineno, step));
        if (std::isnan(out.m_open_kg)) out.m_open_kg = mass;
        out.t_s.push_back(ts);
        out.m_out_kg.push_back(out.m_open_kg - mass);
        out.raw.push_back(line);
    }
    if (out.t_s.size() < 10)
        throw BadFile(fmt::format("{} has {} rows: the run did not get far (at least 10 needed)",
                                  path.string(), out.t_s.size()));
    return out;
}

// A LAMMPS-style text dump: ITEM: TIMESTEP / NUMBER OF ATOMS / BOX BOUNDS / ATOMS id x y z ...
DumpFrame read_dump(const fs::path& p) {
    std::ifstream f(p);
    if (!f) throw BadFile(fmt::format("cannot read {}", p.string()));
    DumpFrame s;
    std::string line;
    long n = -1;
    int lineno = 0;
    std::map<std::string, int> col;
    auto bad = [&](const std::string& why) {
        return BadFile(fmt::format("{}:{}: {}", p.string(), lineno, why));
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
        throw BadFile(
            fmt::format("{}: not a LIGGGHTS dump (no ITEM: NUMBER OF ATOMS)", p.string()));
    return s;
}

}  // namespace siloflux::sim::liggghts
