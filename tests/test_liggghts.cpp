// LIGGGHTS export and import: the deck's geometry and model lines, the import's checks on
// fabricated run folders, and the round trip with the Debian liggghts package.
#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <fmt/format.h>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <regex>
#include <sstream>
#include <tuple>
#include <vector>

#include "apps/cli.hpp"
#include "db/analyses.hpp"
#include "db/database.hpp"
#include "db/trials.hpp"
#include "pipeline/dem_record.hpp"
#include "pipeline/errors.hpp"
#include "pipeline/liggghts.hpp"
#include "process.hpp"

using namespace siloflux;
using siloflux::test::bin;
using siloflux::test::run;
namespace fs = std::filesystem;

namespace {

// Sum of the (signed, z-up) areas of an ASCII STL's facets, and the largest |z| of a vertex.
std::pair<double, double> stl_area(const std::string& stl) {
    std::istringstream in(stl);
    std::string word;
    std::vector<std::array<double, 3>> v;
    double area = 0, zmax = 0;
    while (in >> word) {
        if (word != "vertex") continue;
        std::array<double, 3> p{};
        in >> p[0] >> p[1] >> p[2];
        zmax = std::max(zmax, std::abs(p[2]));
        v.push_back(p);
        if (v.size() == 3) {
            area += 0.5 * ((v[1][0] - v[0][0]) * (v[2][1] - v[0][1]) -
                           (v[2][0] - v[0][0]) * (v[1][1] - v[0][1]));
            v.clear();
        }
    }
    return {area, zmax};
}

bool is_prime(long n) {
    for (long p = 2; p * p <= n; ++p)
        if (n % p == 0) return false;
    return n > 1;
}

// A run folder as LIGGGHTS leaves it, made by hand: the exported deck plus mass.txt and dumps.
std::string fake_run(const std::string& dir, const std::string& mass_text) {
    auto scen = dir + "/s.json";
    std::ofstream(scen)
        << R"({"d": 2, "D": 10, "silo-d": 20, "grains": 400, "discharge-s": 1.0, "no-recycle": true})";
    auto deck = dir + "/deck";
    auto r = run({bin(), "liggghts", "export", scen, deck});
    REQUIRE(r.exit_code == 0);
    // The scenario asks for the default fill, rain, which the deck cannot do: said, not silent.
    CHECK(r.out.find("does not rain them in layer by layer") != std::string::npos);
    std::ofstream(deck + "/mass.txt") << mass_text;
    return deck;
}

// Every field of the DEM record, as both engines must write it: read back as the type, each
// optional present, each number finite, and every key the type writes in the stored record.
void check_every_field(const nlohmann::json& stored) {
    const auto rec = pipeline::DemRecord::from_json(stored);
    CHECK(rec.Q_kg_s.has_value());
    CHECK(rec.Q_se_kg_s.has_value());
    CHECK(rec.Q_ci95_kg_s.has_value());
    const auto& a = rec.aperture;
    CHECK(a.interval_s.has_value());
    CHECK(a.u_area_A_m_s.has_value());
    CHECK(a.u_centre_over_sqrt_gD.has_value());
    CHECK(a.covariance_error.has_value());
    for (double v :
         {a.phi_A, a.uphi_A_m_s, a.u_phase_A_m_s, a.u_centre_m_s, a.u_phase_A_over_sqrt_gD,
          a.flux_from_fields_kg_s, rec.D_over_d, rec.mass_out_kg})
        CHECK(std::isfinite(v));
    CHECK_FALSE(a.r_m.empty());
    CHECK(a.phi_r.size() == a.r_m.size());
    CHECK(a.u_r_m_s.size() == a.r_m.size());
    const auto written = rec.to_json();
    for (const auto& [k, v] : written.items()) {
        INFO(k);
        CHECK(stored.contains(k));
        if (v.is_object())
            for (const auto& [k2, v2] : v.items()) {
                INFO(k2);
                CHECK(stored[k].contains(k2));
                CHECK_FALSE(stored[k][k2].is_null());
            }
    }
}

}  // namespace

TEST_CASE(
    "liggghts export: the plate's hole has the aperture's area, the deck has the paper's contact "
    "model") {
    const double D = 0.010, r_out = 0.014;
    auto [plate, zp] = stl_area(sim::liggghts::plate_stl(D, r_out, 64));
    // The annulus = the outer polygon minus a hole of exactly pi D^2 / 4 (the hole's polygon
    // has the circle's area by construction; the outer edge is an inscribed 64-gon).
    const double outer = 0.5 * 64 * r_out * r_out * std::sin(2 * M_PI / 64);
    CHECK(plate == Approx(outer - M_PI * D * D / 4).epsilon(1e-9));
    CHECK(zp == 0.0);
    auto [plug, zq] = stl_area(sim::liggghts::plug_stl(D, 0.004, 64));
    CHECK(plug == Approx(0.5 * 64 * 0.009 * 0.009 * std::sin(2 * M_PI / 64)).epsilon(1e-9));

    pipeline::DemArgs a;
    a.d_mm = 2.0;
    a.d_std_mm = 0.2;
    a.D_mm = 10;
    a.silo_d_mm = 20;
    a.grains = 400;
    auto deck = pipeline::make_liggghts_deck(a, 1.5);
    std::string in;
    for (const auto& [name, text] : deck.files)
        if (name == "in.silo") in = text;
    REQUIRE_FALSE(in.empty());
    CHECK(in.find("soft_particles  yes") != std::string::npos);  // E = 1 MPa is refused without it
    CHECK(in.find("pair_style      gran model hertz tangential history rolling_friction cdt") !=
          std::string::npos);
    CHECK(in.find("youngsModulus peratomtype 1000000") != std::string::npos);
    CHECK(in.find("coefficientRestitution peratomtypepair 1 0.5") != std::string::npos);
    CHECK(in.find("coefficientRollingFriction peratomtypepair 1 0.01") != std::string::npos);
    CHECK(in.find("particles_in_region 400") != std::string::npos);
    // The mini-DEM's safe step, in the deck and the manifest alike.
    double dt = deck.manifest["dt_s"];
    CHECK(dt == Approx(a.config().safe_dt()).epsilon(1e-12));
    CHECK(in.find(fmt::format("timestep        {:.9g}", dt)) != std::string::npos);
    // Seven size classes, number weights summing to 1; every seed a prime above 10000.
    std::smatch m;
    std::regex dist("particledistribution/discrete/numberbased (\\d+) 7((?: pts\\d [0-9.e-]+){7})");
    REQUIRE(std::regex_search(in, m, dist));
    double sum = 0;
    std::istringstream ws(m[2].str());
    std::string id;
    double w = 0;
    while (ws >> id >> w) sum += w;
    CHECK(sum == Approx(1.0).epsilon(1e-6));
    std::regex seed("(?:particletemplate/sphere|numberbased|seed) (\\d+)");
    int seeds = 0;
    for (auto it = std::sregex_iterator(in.begin(), in.end(), seed); it != std::sregex_iterator();
         ++it, ++seeds) {
        long s = std::stol((*it)[1].str());
        CHECK(s > 10000);
        CHECK(is_prime(s));
    }
    CHECK(seeds == 9);  // 7 templates, the distribution, the insertion
    // Both engines count a grain as gone at the same plane, the mini-DEM's exit plane (two of the
    // largest diameters below the plate), not at the plate: over the 30 mm, 4000-grain deck's
    // window at D/d 7, counting at the plate put LIGGGHTS' Q 0.8-0.9 % lower for the same
    // trajectories (docs/dem.md).
    const double z_exit = a.config().exit_z();
    CHECK(z_exit == Approx(-4 * 0.5 * (2e-3 + 3 * 0.2e-3)).epsilon(1e-12));
    CHECK(deck.manifest["exit_plane_z_m"].get<double>() == z_exit);
    std::regex region(
        "region in_silo cylinder z 0\\.0 0\\.0 ([0-9.e-]+) ([0-9.e-]+) ([0-9.e-]+) units box");
    REQUIRE(std::regex_search(in, m, region));
    CHECK(std::stod(m[2].str()) == Approx(z_exit).epsilon(1e-8));
    // And the manifest's scenario says how the deck fills, so `dem run` can do the same.
    CHECK(deck.manifest["scenario"]["fill"] == "pack");
    CHECK(deck.manifest["scenario"]["fall-s"].get<double>() == 1.5);
    // The slices for the pictures: a write_dump of the grains within the largest radius (1.3 mm)
    // of y = 0 at the opening, between the discharge's two halves and at the end; the halves'
    // steps add up to the discharge's (2 s by default).
    std::regex slices(
        "write_dump all custom slices/slice_opening\\.txt id x y z vx vy vz radius modify thresh "
        "y > -0\\.0013 thresh y < 0\\.0013\nrun (\\d+)\nwrite_dump all custom "
        "slices/slice_mid\\.txt [^\\n]*\nrun (\\d+)\nwrite_dump all custom slices/slice_end\\.txt");
    REQUIRE(std::regex_search(in, m, slices));
    CHECK(std::stol(m[1].str()) + std::stol(m[2].str()) == std::lround(2.0 / dt));
    CHECK(std::abs(std::stol(m[1].str()) - std::stol(m[2].str())) <= 1);
    CHECK(deck.manifest["slices_dir"] == "slices");
}

TEST_CASE(
    "scenario counts and seeds: whole numbers in range, refused by name before any conversion") {
    // {"grains": 10111111111} was found by fuzz_scenario: it reached a double-to-int conversion
    // out of the int's range, which has no defined result.
    auto refused = [](const std::string& text, const std::string& expect) {
        pipeline::DemArgs a;
        INFO(text);
        try {
            a.from_json(nlohmann::json::parse(text), "s.json");
            (void)a.config();
            FAIL("accepted");
        } catch (const pipeline::BadInput& e) {
            INFO(e.what());
            CHECK(std::string(e.what()).find(expect) != std::string::npos);
        }
    };
    refused(R"({"grains": 10111111111})",
            "s.json: 'grains' must be a whole number from 0 to 20000000");
    refused(R"({"grains": 2000.5})", "'grains' must be a whole number");
    refused(R"({"grains": -1})", "'grains' must be a whole number");
    refused(R"({"threads": 1e300})", "'threads' must be a whole number from 1 to 256");
    refused(R"({"threads": 0})", "'threads' must be a whole number from 1 to 256");
    refused(R"({"seed": -1})", "'seed' must be a whole number");
    refused(R"({"seed": 1e30})", "'seed' must be a whole number");
    refused(R"({"fill-kg": 1e300})", "at most 20000000");
    refused(R"({"fill-kg": 0.5, "d": 0})", "--d must be > 0 mm, not 0");
    refused(R"({"fill": "sand"})", "s.json: 'fill' must be \"rain\" or \"pack\", not \"sand\"");
    refused(R"({"fill": 1})", "'fill' must be \"rain\" or \"pack\", not 1");
    // Good values: an integer seed is taken exactly, even above 2^53.
    pipeline::DemArgs a;
    a.from_json(
        nlohmann::json::parse(R"({"grains": 400, "threads": 2, "seed": 18446744073709551615})"),
        "s.json");
    auto c = a.config();
    CHECK(c.grains == 400);
    CHECK(c.threads == 2);
    CHECK(c.seed == 18446744073709551615ULL);
    a.from_json(nlohmann::json::parse(R"({"grains": 4e2, "seed": 7.0})"), "s.json");
    CHECK(a.config().grains == 400);
    CHECK(a.config().seed == 7);
}

TEST_CASE("liggghts export and import: bad input is named, exit code 2, nothing written") {
    auto dir = test::temp_dir();
    std::ofstream(dir + "/bad.json") << R"({"d": 2, "colour": "blue"})";
    auto r = run({bin(), "liggghts", "export", dir + "/bad.json", dir + "/out"});
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("colour") != std::string::npos);
    CHECK_FALSE(fs::exists(dir + "/out"));
    std::ofstream(dir + "/few.json") << R"({"grains": 3})";
    r = run({bin(), "liggghts", "export", dir + "/few.json", dir + "/out"});
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("at least 10 grains") != std::string::npos);
    CHECK_FALSE(fs::exists(dir + "/out"));
    // An export does not overwrite a folder with something in it.
    fs::create_directories(dir + "/full");
    std::ofstream(dir + "/full/keep.txt") << "mine";
    std::ofstream(dir + "/ok.json") << R"({"grains": 100})";
    r = run({bin(), "liggghts", "export", dir + "/ok.json", dir + "/full"});
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("not empty") != std::string::npos);
    CHECK(fs::exists(dir + "/full/keep.txt"));

    const std::string db = dir + "/l.db";
    // Not run yet: no mass.txt.
    auto deck = fake_run(dir, "");
    fs::remove(deck + "/mass.txt");
    r = run({bin(), "liggghts", "import", deck, "--db", db});
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("has LIGGGHTS run the deck") != std::string::npos);
    // A malformed row: its line number.
    fs::remove_all(deck);
    deck = fake_run(dir, "# step mass_in_silo_kg\n56100 0.0041\n56287 lots\n");
    r = run({bin(), "liggghts", "import", deck, "--db", db});
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("mass.txt:3") != std::string::npos);
    // Time going backwards.
    fs::remove_all(deck);
    deck = fake_run(dir, "56287 0.0041\n56100 0.0040\n");
    r = run({bin(), "liggghts", "import", deck, "--db", db});
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("backwards") != std::string::npos);
    // A dump without the radius column.
    fs::remove_all(deck);
    std::string rows;
    for (int k = 0; k < 40; ++k) rows += fmt::format("{} {}\n", 56100 + 187 * k, 0.0041 - 1e-5 * k);
    deck = fake_run(dir, rows);
    std::ofstream(deck + "/aperture/dump.57908.txt")
        << "ITEM: TIMESTEP\n57908\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS\n0 1\n0 1\n0 "
           "1\nITEM: ATOMS id x y z vx vy vz\n"
           "1 0 0 0 0 0 -1\n";
    r = run({bin(), "liggghts", "import", deck, "--db", db});
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("no 'radius' column") != std::string::npos);
    // A damaged manifest: each bad value is named before anything is converted (an open_step of
    // 1e300 would reach a double-to-integer conversion with no defined result; found by reading).
    for (const auto& [key, value, expect] :
         std::vector<std::tuple<std::string, nlohmann::json, std::string>>{
             {"open_step", 1e300, "'open_step' must be a whole number of steps"},
             {"open_step", -5, "'open_step' must be a whole number of steps"},
             {"dt_s", "fast", "'dt_s' must be a time step"},
             {"dt_s", 0, "'dt_s' must be a time step"},
             {"mass_file", 3, "'mass_file' must be a file name"},
             {"scenario",
              {{"grains", 1e300}},
              "'grains' must be a whole number from 0 to 20000000"}}) {
        fs::remove_all(deck);
        deck = fake_run(dir, rows);
        nlohmann::json m;
        std::ifstream(deck + "/siloflux-export.json") >> m;
        if (key == "scenario")
            m[key]["grains"] = value["grains"];
        else
            m[key] = value;
        std::ofstream(deck + "/siloflux-export.json") << m.dump();
        r = run({bin(), "liggghts", "import", deck, "--db", db});
        INFO(key << " = " << value.dump() << " -> " << r.err);
        CHECK(r.exit_code == 2);
        CHECK(r.err.find(expect) != std::string::npos);
    }
    // Not an export at all.
    r = run({bin(), "liggghts", "import", dir, "--db", db});
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("siloflux liggghts export") != std::string::npos);
    CHECK_FALSE(fs::exists(db));
    fs::remove_all(dir);
}

TEST_CASE(
    "liggghts import: a run cut off is refused (--partial: interrupted), a torn line is no "
    "sample, the same run is imported once") {
    auto dir = test::temp_dir();
    auto deck = fake_run(dir, "");
    nlohmann::json m;
    std::ifstream(deck + "/siloflux-export.json") >> m;
    const double dt = m["dt_s"];
    const long open = m["open_step"], every = m["print_every"];
    // M(t) of a whole 1.0 s discharge, a row per print, 3 g/s; and the same cut at 0.38 s, its
    // last line torn while being written (no line end), as a run killed at a time limit leaves.
    std::string full, cut;
    for (long k = 0; static_cast<double>(k * every) * dt <= 1.0; ++k) {
        const double t = static_cast<double>(k * every) * dt;
        const auto row = fmt::format("{} {:.7g}\n", open + k * every, 0.0041 - 0.003 * t);
        full += row;
        if (t <= 0.38) cut += row;
    }
    cut += "70312 0.0015";
    const std::string db = dir + "/l.db";
    std::ofstream(deck + "/mass.txt") << cut;
    auto r = run({bin(), "liggghts", "import", deck, "--db", db, "--no-pictures"});
    CHECK(r.exit_code == 2);
    CHECK_THAT(r.err, Catch::Contains("the run ended at 0.38 s of 1.00 s"));
    CHECK_FALSE(fs::exists(db));
    r = run(
        {bin(), "liggghts", "import", deck, "--db", db, "--no-pictures", "--partial", "--json"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    {
        db::Database d(db, db::OpenMode::existing);
        auto t = db::find_trial(d, "1");
        CHECK(t.status == db::TrialStatus::interrupted);
        CHECK_THAT(t.reason, Catch::Contains("the run ended at 0.38 s of 1.00 s"));
        // The torn line is no sample: every stored mass is a row of the file, none 1.5 g.
        auto rows = db::load_sample_rows(d, 1);
        CHECK(rows.size() == static_cast<std::size_t>(std::count(cut.begin(), cut.end(), '\n')));
        for (const auto& s : rows) CHECK(s.raw.find("70312") == std::string::npos);
        bool torn = false;
        for (const auto& e : db::load_events(d, 1)) torn = torn || e.kind == "torn_line";
        CHECK(torn);
    }
    // The whole run: complete; a second import of it adds nothing, --again a marked copy.
    std::ofstream(deck + "/mass.txt") << full;
    r = run({bin(), "liggghts", "import", deck, "--db", db, "--no-pictures"});
    REQUIRE(r.exit_code == 0);
    r = run({bin(), "liggghts", "import", deck, "--db", db, "--no-pictures"});
    CHECK(r.exit_code == 2);
    CHECK_THAT(r.err, Catch::Contains("already imported as trial 2"));
    r = run({bin(), "liggghts", "import", deck, "--db", db, "--no-pictures", "--again"});
    CHECK(r.exit_code == 0);
    {
        db::Database d(db, db::OpenMode::existing);
        CHECK(db::list_trials(d).size() == 3);
        CHECK(db::find_trial(d, "2").status == db::TrialStatus::complete);
        auto copy = db::find_trial(d, "3");
        CHECK(copy.copy_kind == db::CopyKind::import);
        CHECK(copy.copy_of_uid == db::find_trial(d, "2").uid);
    }
    fs::remove_all(dir);
}

namespace {

// Two cases of 300 grains of 2 mm glass through D = 8 and 10 mm, 1 s of fill, 0.6 s of
// discharge: about 20 s of LIGGGHTS each on one core. The bed is shallow: this checks the
// plumbing and the mass balance, not the steady flux (that is the LIGGGHTS benchmark's).
// `extra` adds keys to the base.
std::string tiny_campaign(const std::string& extra = "") {
    return fmt::format(R"({{"name": "tiny",
  "base": {{"silo-d": 20, "grains": 300, "discharge-s": 0.6, "no-recycle": true, "fill": "pack"{}}},
  "grains": [{{"name": "glass2", "d": 2}}], "apertures": [8, 10], "repeats": 1, "seed": 5}})",
                       extra);
}

std::string read_text(const std::string& path) {
    std::ifstream f(path);
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
}

}  // namespace

TEST_CASE(
    "the Slurm job: run from Slurm's spool copy in any folder, asks for memory and cores, says "
    "why a case failed or was cut off, chains the import") {
    auto dir = test::temp_dir();
    std::ofstream(dir + "/c.json") << tiny_campaign();
    const auto out = dir + "/out";
    auto r =
        run({bin(), "liggghts", "export", "--campaign", dir + "/c.json", out, "--time", "0:30:00"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    const auto sbatch = read_text(out + "/siloflux-campaign.sbatch");
    const auto abs = fs::absolute(out).lexically_normal().string();
    CHECK_THAT(sbatch, Catch::Contains("#SBATCH --chdir=" + abs + "\n"));
    CHECK_THAT(sbatch, Catch::Contains("#SBATCH --cpus-per-task=1\n"));
    CHECK_THAT(sbatch, Catch::Contains("#SBATCH --mem-per-cpu="));
    CHECK_THAT(sbatch, Catch::Contains("#SBATCH --signal=B:USR1@180\n"));  // a tenth of 30 min
    CHECK_THAT(sbatch, Catch::Contains("# module load"));
    CHECK(sbatch.find("--oversubscribe") == std::string::npos);  // it would hide a bad allocation

    // Stand-ins for mpirun and LIGGGHTS: mpirun runs its command; LIGGGHTS writes M(t), writes
    // nothing, or runs on until it is stopped, as FAKE says.
    const auto bin_dir = dir + "/fake";
    fs::create_directories(bin_dir);
    std::ofstream(bin_dir + "/mpirun") << "#!/bin/bash\n[ \"$1\" = -np ] && shift 2\nexec \"$@\"\n";
    std::ofstream(bin_dir + "/liggghts")
        << "#!/bin/bash\ncase $FAKE in\n  ok) echo '1 0.004' > mass.txt ;;\n  empty) ;;\n"
           "  slow) echo '1 0.004' > mass.txt; exec sleep 30 ;;\nesac\n";
    std::ofstream(bin_dir + "/sbatch")
        << "#!/bin/bash\necho \"$*\" >> " << dir << "/sbatch.calls\n"
        << "n=$(wc -l < " << dir << "/sbatch.calls)\necho \"$((1000 + n));cluster\"\n";
    for (const char* f : {"mpirun", "liggghts", "sbatch"})
        fs::permissions(bin_dir + "/" + f, fs::perms::owner_all, fs::perm_options::add);
    // Slurm runs a copy of the script from its spool folder, in the --chdir folder; here the
    // copy runs from the parent folder, so only the script's own path can find the campaign.
    const auto spool = dir + "/spool/slurm_script";
    fs::create_directories(dir + "/spool");
    fs::copy_file(out + "/siloflux-campaign.sbatch", spool);
    auto task = [&](int n, const std::string& fake, const std::string& then = "") {
        return run({"/bin/bash", "-c",
                    fmt::format("cd {} && export PATH={}:$PATH FAKE={} SLURM_ARRAY_TASK_ID={} && "
                                "bash {} {}",
                                dir, bin_dir, fake, n, spool, then)},
                   std::chrono::seconds(60));
    };
    const auto case1 = out + "/cases/glass2-D8-r1", case2 = out + "/cases/glass2-D10-r1";
    auto ok = task(1, "ok");
    INFO(ok.out << ok.err);
    CHECK(ok.exit_code == 0);
    CHECK(fs::exists(case1 + "/done"));
    // LIGGGHTS that ends well but writes no M(t): said, not "exit status 0".
    auto empty = task(2, "empty");
    CHECK(empty.exit_code == 1);
    CHECK_THAT(read_text(case2 + "/failed"),
               Catch::Contains("LIGGGHTS ended (exit status 0) but wrote no M(t) into mass.txt"));
    CHECK_FALSE(fs::exists(case2 + "/done"));
    // Slurm's warning before the time limit: the case is marked cut off, the run stopped.
    auto cut = run({"/bin/bash", "-c",
                    fmt::format("cd {} && export PATH={}:$PATH FAKE=slow SLURM_ARRAY_TASK_ID=2 && "
                                "(bash {} & p=$!; sleep 1; kill -USR1 $p; wait $p)",
                                dir, bin_dir, spool)},
                   std::chrono::seconds(60));
    INFO(cut.out << cut.err);
    CHECK(cut.exit_code == 1);
    CHECK_THAT(read_text(case2 + "/failed"), Catch::Contains("stopped by Slurm's time limit"));
    CHECK_THAT(cut.err, Catch::Contains("CUT OFF by the time limit (0:30:00)"));
    // A case done before is skipped when the array runs again.
    CHECK_THAT(task(1, "empty").out, Catch::Contains("finished before, skipped"));

    // submit.sh: the array, then the import after every task has ended well.
    auto sub =
        run({"/bin/bash", "-c", fmt::format("cd / && PATH={}:$PATH {}/submit.sh", bin_dir, out)});
    INFO(sub.out << sub.err);
    CHECK(sub.exit_code == 0);
    CHECK(read_text(dir + "/sbatch.calls") ==
          "--parsable siloflux-campaign.sbatch\n"
          "--parsable --dependency=afterok:1001 siloflux-import.sbatch\n");
    CHECK_THAT(read_text(out + "/siloflux-import.sbatch"),
               Catch::Contains("liggghts import " + abs + " --db"));
    // A folder whose path an #SBATCH line cannot hold is refused before anything is written.
    auto blank = run({bin(), "liggghts", "export", "--campaign", dir + "/c.json", dir + "/a b"});
    CHECK(blank.exit_code == 2);
    CHECK_THAT(blank.err, Catch::Contains("has a blank or a quote in its path"));
    CHECK_FALSE(fs::exists(dir + "/a b"));
    fs::remove_all(dir);
}

TEST_CASE(
    "liggghts campaign: exported, run by run-local.sh with Debian's liggghts, imported twice, "
    "analysed beside the mini-DEM's") {
    auto dir = test::temp_dir();
    // Frames of every grain at 10 Hz: LIGGGHTS' dump custom/vtk, the mini-DEM's own writer.
    std::ofstream(dir + "/c.json")
        << tiny_campaign(fmt::format(R"(, "dump": "{}/mini-frames", "dump-hz": 10)", dir));
    const auto out = dir + "/out";
    auto r = run({bin(), "liggghts", "export", "--campaign", dir + "/c.json", out, "--fill-s",
                  "1.0", "--ranks", "2", "--time", "0:30:00", "--partition", "short"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    // The Slurm settings at the top, as given; the account left for the user to fill in.
    auto sbatch = read_text(out + "/siloflux-campaign.sbatch");
    CHECK(sbatch.find("#SBATCH --array=1-2\n") != std::string::npos);
    CHECK(sbatch.find("#SBATCH --ntasks=2\n") != std::string::npos);
    CHECK(sbatch.find("#SBATCH --time=0:30:00\n") != std::string::npos);
    CHECK(sbatch.find("#SBATCH --partition=short\n") != std::string::npos);
    CHECK(sbatch.find("##SBATCH --account=ACCOUNT\n") != std::string::npos);
    CHECK(sbatch.find("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1") != std::string::npos);
    CHECK(read_text(out + "/cases.txt") == "cases/glass2-D8-r1\ncases/glass2-D10-r1\n");
    // The cases and seeds of `simulate --campaign` (the campaign's seed, then one more a case).
    nlohmann::json m;
    std::ifstream(out + "/siloflux-campaign.json") >> m;
    REQUIRE(m["cases"].size() == 2);
    CHECK(m["cases"][0]["case"] == "glass2-D8-r1");
    CHECK(m["cases"][1]["seed"] == 6);
    nlohmann::json deck;
    std::ifstream(out + "/cases/glass2-D10-r1/siloflux-export.json") >> deck;
    CHECK(deck["scenario"]["seed"] == 6);
    CHECK(deck["scenario"]["D"] == 10.0);

    auto lig = run({out + "/run-local.sh", "-j", "2"}, std::chrono::seconds(600));
    INFO("liggghts is installed by scripts/setup.sh; " << lig.out << lig.err);
    REQUIRE(lig.exit_code == 0);
    CHECK(fs::exists(out + "/cases/glass2-D8-r1/done"));
    CHECK(fs::exists(out + "/cases/glass2-D10-r1/done"));
    // LIGGGHTS' frames of the grains open in VTK's own reader (Debian's python3-vtk9).
    if (run({"/usr/bin/python3", "-c", "import vtk"}).exit_code == 0) {
        std::vector<std::string> vtp;
        for (const auto& e : fs::directory_iterator(out + "/cases/glass2-D8-r1/grains"))
            if (e.path().filename().string().rfind("grains_", 0) == 0 &&
                e.path().extension() == ".vtp")
                vtp.push_back(e.path().string());
        REQUIRE(vtp.size() >= 5);  // 10 Hz over 0.6 s
        auto rd = run({"/usr/bin/python3", SILOFLUX_TESTS_DIR "/vtk_read.py", vtp.front()});
        INFO(rd.err);
        REQUIRE(rd.exit_code == 0);
        auto f = nlohmann::json::parse(rd.out);
        CHECK(f["points"].get<int>() > 0);
        CHECK(f["points"].get<int>() <= 300);
        CHECK(f["radius_range"][0].get<double>() == Approx(0.001).epsilon(1e-6));
        CHECK(f["max_rho_plus_r"].get<double>() < 0.010 + 0.02 * 0.002);
    } else {
        WARN("no VTK for Python: LIGGGHTS' frames not read back (scripts/setup.sh installs it)");
    }
    // Run again, it runs nothing.
    lig = run({out + "/run-local.sh"});
    CHECK(lig.exit_code == 0);
    CHECK(lig.out.find("0 cases run, 2 finished before, 0 failed") != std::string::npos);

    const auto db = dir + "/l.db";
    auto im = run({bin(), "liggghts", "import", out, "--db", db, "--json"});
    INFO(im.err);
    REQUIRE(im.exit_code == 0);
    auto j = nlohmann::json::parse(im.out);
    REQUIRE(j["cases"].size() == 2);
    const double grain_kg = 2500 * M_PI / 6 * 8e-9;
    for (const auto& c : j["cases"]) {
        CHECK(c["state"] == "imported");
        CHECK(c["trial"]["ok"] == true);
        // The deck's slices (write_dump at the opening, after half the steps, at the end) drawn
        // as the mini-DEM's and stored with the trial.
        CHECK(c["pictures"] == nlohmann::json::array({"slice_opening", "slice_mid", "slice_end"}));
        CHECK_FALSE(c.contains("pictures_error"));
    }
    {
        db::Database d(db, db::OpenMode::existing);
        SQLite::Statement q(d.sql(),
                            "SELECT p.name, p.t_s, length(p.data) FROM trial_pictures p JOIN "
                            "trials t ON t.id = p.trial_id WHERE t.source = 'liggghts' ORDER BY "
                            "p.trial_id, p.rowid");
        int n = 0;
        while (q.executeStep()) {
            const double want = 0.3 * (n % 3);  // 0, 0.3 and 0.6 s of the 0.6 s discharge
            INFO(q.getColumn(0).getString());
            CHECK(q.getColumn(1).getDouble() == Approx(want).margin(1e-4));  // to a step
            CHECK(q.getColumn(2).getInt() > 10000);  // discs, walls, a colour bar
            ++n;
        }
        CHECK(n == 6);
    }
    {
        db::Database d(db, db::OpenMode::existing);
        SQLite::Statement q(d.sql(),
                            "SELECT json_extract(t.scenario_json, '$.campaign'), "
                            "json_extract(t.scenario_json, '$.case'), g.name, a.name, "
                            "json_extract(a2.results_json, '$.mass_in_silo_at_opening_kg'), "
                            "json_extract(a2.results_json, '$.mass_out_kg'), "
                            "(SELECT count(*) FROM samples s WHERE s.trial_id = t.id) "
                            "FROM trials t JOIN grains g ON g.id = t.grain_id "
                            "JOIN apertures a ON a.id = t.aperture_id "
                            "JOIN analyses a2 ON a2.trial_id = t.id AND a2.method = 'dem' "
                            "WHERE t.source = 'liggghts' ORDER BY t.id");
        int n = 0;
        while (q.executeStep()) {
            ++n;
            CHECK(q.getColumn(0).getString() == "tiny");
            CHECK(q.getColumn(1).getString() == (n == 1 ? "glass2-D8-r1" : "glass2-D10-r1"));
            CHECK(q.getColumn(2).getString() == "glass2");
            CHECK(q.getColumn(3).getString() == (n == 1 ? "sim-D8" : "sim-D10"));
            // Mass balance: the silo held 300 grains at the opening (LIGGGHTS prints the mass to
            // 6 digits, hence 1e-5); some of them left, none was invented.
            CHECK(q.getColumn(4).getDouble() == Approx(300 * grain_kg).epsilon(1e-5));
            CHECK(q.getColumn(5).getDouble() > 20 * grain_kg);
            CHECK(q.getColumn(5).getDouble() <= 300 * grain_kg * (1 + 1e-5));
            CHECK(q.getColumn(6).getInt() >= 100);  // 200 Hz for 0.6 s
        }
        CHECK(n == 2);
    }
    // A case's folder is a deck of its own: imported alone, with catalog names given.
    auto one = run({bin(), "liggghts", "import", out + "/cases/glass2-D8-r1", "--db",
                    dir + "/one.db", "--json"});
    INFO(one.err);
    CHECK(one.exit_code == 0);
    if (one.exit_code == 0) {
        auto o = nlohmann::json::parse(one.out);
        CHECK(o["samples"].get<int>() >= 100);
        CHECK(o["snapshots"].get<int>() >= 10);  // 20 Hz for 0.6 s
        CHECK(o["dem"]["aperture"]["phi_A"].get<double>() > 0);
    }
    // A second import adds nothing.
    im = run({bin(), "liggghts", "import", out, "--db", db});
    CHECK(im.exit_code == 0);
    CHECK(im.out.find("0 imported, 2 in the database before, 0 unfinished, 0 failed") !=
          std::string::npos);
    // The mini-DEM's run of the same campaign beside it: each engine's cases are its own.
    auto sim =
        run({bin(), "simulate", "--campaign", dir + "/c.json", "--db", db, "--quiet", "--json"},
            std::chrono::seconds(300));
    INFO(sim.err);
    REQUIRE(sim.exit_code == 0);  // a case that finds no flux is recorded all the same
    const auto sj = nlohmann::json::parse(sim.out);
    CHECK(sj["recorded"] == 2);  // the LIGGGHTS trials of the same cases do not count as done
    CHECK(sj["done_before"] == 0);
    CHECK(sj["failed"] == 0);
    im = run({bin(), "liggghts", "import", out, "--db", db});
    CHECK(im.out.find("0 imported, 2 in the database before") != std::string::npos);
    // The mini-DEM's cases ran side by side, each dumping into a folder of its own.
    CHECK(fs::exists(dir + "/mini-frames/glass2-D8-r1/grains.pvd"));
    CHECK(fs::exists(dir + "/mini-frames/glass2-D10-r1/grains.pvd"));
    for (const char* source : {"liggghts", "simulation"}) {
        auto list = run({bin(), "trials", "list", "--db", db, "--source", source, "--json"});
        REQUIRE(list.exit_code == 0);
        CHECK(nlohmann::json::parse(list.out).size() == 2);
    }
    // The campaign analysis takes the LIGGGHTS trials alone with --source. Decks this small
    // drain unsteadily (their windows' slopes change by more than 10 %: curved, left out of a
    // campaign by default); --accept-curved, since what is checked is that they reach it.
    auto an = run({bin(), "analyze", "--db", db, "--campaign", "--source", "liggghts", "--phi-ff",
                   "0.56", "--accept-curved", "--json"});
    INFO(an.err);
    REQUIRE(an.exit_code == 0);
    auto a = nlohmann::json::parse(an.out);
    REQUIRE(a["groups"].size() == 2);
    for (const auto& g : a["groups"]) CHECK(g["n"] == 1);
    // One DEM record for both engines: each writes every field.
    {
        db::Database d(db, db::OpenMode::existing);
        int records = 0;
        for (const auto& t : db::list_trials(d)) {
            INFO("trial " << t.id << " (" << db::to_string(t.source) << ")");
            for (const auto& rec : db::trial_analysis_records(d, t.id))
                if (rec.method == "dem") {
                    check_every_field(nlohmann::json::parse(rec.results_json));
                    ++records;
                }
        }
        CHECK(records == 4);  // two cases, each by both engines
    }
    // The figures of a LIGGGHTS-only campaign: the DEM's (Figs. 3a, S3, S4) from its records.
    // Fig. S3 draws u_c and <u_z>_A for each group, Fig. 3a <u_z>_A alone, each point a marker
    // (a small closed outline in the SVG) in the data and the legend: S3 carries twice 3a's
    // markers when every group's u_c is drawn. (LIGGGHTS' records lacked u_c: S3 had the u_c
    // legend entry and none of its points.)
    const auto rep = dir + "/report";
    auto rp = run({bin(), "report", "--db", db, "--source", "liggghts", "--phi-ff", "0.56",
                   "--accept-curved", "-o", rep});
    INFO(rp.err);
    REQUIRE(rp.exit_code == 0);
    for (const char* fig : {"fig3a_uz_vs_ratio", "figS3_uc_uz_vs_ratio", "figS4_phi_vs_ratio"})
        REQUIRE(fs::exists(rep + "/" + fig + ".svg"));
    auto symbols = [&](const char* fig) {
        const auto text = read_text(rep + "/" + fig + ".svg");
        std::size_t n = 0;
        for (auto at = text.find("points=\""); at != std::string::npos;
             at = text.find("points=\"", at + 1)) {
            std::istringstream pts(text.substr(at + 8, text.find('"', at + 8) - at - 8));
            std::vector<std::pair<double, double>> p;
            double x = 0, y = 0;
            char comma = 0;
            while (pts >> x >> comma >> y) p.emplace_back(x, y);
            if (p.size() < 4 || p.front() != p.back()) continue;
            double w = 0;
            for (auto [px, py] : p)
                w = std::max({w, std::abs(px - p[0].first), std::abs(py - p[0].second)});
            n += w < 2 * 1004 / 85.0;  // no wider than 2 mm at 85 mm = 1004 px
        }
        return n;
    };
    const auto in_3a = symbols("fig3a_uz_vs_ratio"), in_S3 = symbols("figS3_uc_uz_vs_ratio");
    CHECK(in_3a >= 2);  // at least the two groups' points
    CHECK(in_S3 == 2 * in_3a);
    fs::remove_all(dir);
}

namespace {
// M(t) as LIGGGHTS printed it: step -> mass in the silo (kg), the comment line left out.
std::map<long, double> mass_rows(const std::string& path) {
    std::map<long, double> out;
    std::ifstream f(path);
    for (std::string l; std::getline(f, l);) {
        if (l.empty() || l[0] == '#') continue;
        std::istringstream in(l);
        long step = 0;
        double m = 0;
        if (in >> step >> m) out[step] = m;
    }
    return out;
}
}  // namespace

TEST_CASE(
    "a LIGGGHTS case cut off by its time limit resumes from its restart file and ends whole") {
    // One case of 300 grains, run twice with Debian's LIGGGHTS: through the Slurm job without a
    // break (the reference), and cut off by Slurm's warning in its discharge, then submitted
    // again. The second submission resumes from the newest restart file the run got past.
    auto dir = test::temp_dir();
    std::ofstream(dir + "/c.json") << R"({"name": "cut",
  "base": {"silo-d": 20, "grains": 300, "discharge-s": 0.6, "no-recycle": true, "fill": "pack"},
  "grains": [{"name": "glass2", "d": 2}], "apertures": [10], "repeats": 1, "seed": 5})";
    for (const char* out : {"/whole", "/cut"}) {
        auto r = run({bin(), "liggghts", "export", "--campaign", dir + "/c.json", dir + out,
                      "--fill-s", "1.0", "--time", "0:30:00"});
        INFO(r.err);
        REQUIRE(r.exit_code == 0);
    }
    const std::string case_dir = "/cases/glass2-D10-r1";
    nlohmann::json deck;
    std::ifstream(dir + "/cut" + case_dir + "/siloflux-export.json") >> deck;
    const long open_step = deck["open_step"], every = deck["restart"]["every"],
               last_step = deck["restart"]["last_step"];
    CHECK(every == 1000);  // a hundredth of the 22,418 steps of discharge, at least 1000
    auto task = [&](const std::string& out, const std::string& then) {
        const auto spool = dir + out + "-spool.sh";
        fs::copy_file(dir + out + "/siloflux-campaign.sbatch", spool,
                      fs::copy_options::overwrite_existing);
        return run({"/bin/bash", "-c",
                    fmt::format("cd {} && export SLURM_ARRAY_TASK_ID=1 && {}", dir,
                                then.empty() ? "bash " + spool : then + " " + spool)},
                   std::chrono::seconds(600));
    };
    auto whole = task("/whole", "");
    INFO("liggghts is installed by scripts/setup.sh; " << whole.out << whole.err);
    REQUIRE(whole.exit_code == 0);
    // Cut off once M(t) is 6000 steps into the discharge: Slurm's USR1 to the batch shell.
    const long cut_after = open_step + 6000;
    auto cut = task("/cut",
                    fmt::format("bash -c 'bash \"$0\" & p=$!; m={}/cut{}/mass.txt; until [ -f $m ] "
                                "&& awk \"!/^#/ {{ s = \\$1 }} END {{ exit !(s > {}) }}\" $m; do "
                                "sleep 0.05; done; kill -USR1 $p; wait $p'",
                                dir, case_dir, cut_after));
    INFO(cut.out << cut.err);
    CHECK(cut.exit_code == 1);
    const auto cdir = dir + "/cut" + case_dir;
    CHECK_THAT(read_text(cdir + "/failed"), Catch::Contains("submit again, and it resumes"));
    const auto before = mass_rows(cdir + "/mass.txt");
    REQUIRE_FALSE(before.empty());
    CHECK(before.rbegin()->first > cut_after);
    CHECK(before.rbegin()->first < last_step);  // cut off before the end
    // Submitted again: it resumes, and ends done.
    auto again = task("/cut", "");
    INFO(again.out << again.err);
    REQUIRE(again.exit_code == 0);
    CHECK_THAT(again.out, Catch::Contains("resumes from restart/silo."));
    CHECK(fs::exists(cdir + "/done"));
    CHECK_FALSE(fs::exists(cdir + "/failed"));
    CHECK_FALSE(fs::exists(cdir + "/mass.resume.txt"));
    const auto resumed_from =
        std::stol(again.out.substr(again.out.find("resumes from restart/silo.") + 26));  // its step
    CHECK(resumed_from % every == 0);
    CHECK(resumed_from > open_step);
    CHECK(resumed_from < before.rbegin()->first);
    // M(t) whole: every step of the print interval once, from the opening to the end, as in the
    // run without a break; the same rows, bit for bit, to the restart's step (one run to there);
    // after it within 10 grains (2.6e-5 kg each) of the run without a break: a resumed run is
    // not the same bits (LIGGGHTS builds its neighbour lists anew from the restart file, and the
    // flow is chaotic), and the prototype run of this case differed by 4 grains at most.
    const auto a = mass_rows(dir + "/whole" + case_dir + "/mass.txt"),
               b = mass_rows(cdir + "/mass.txt");
    REQUIRE(a.size() > 100);
    CHECK(b.size() == a.size());
    const double grain_kg = 2500 * M_PI / 6 * 8e-9;
    int same_before = 0;
    for (const auto& [step, m] : a) {
        INFO("step " << step);
        auto it = b.find(step);
        REQUIRE(it != b.end());
        if (step <= resumed_from) {
            CHECK(it->second == m);
            ++same_before;
        } else {
            CHECK(std::abs(it->second - m) <= 10 * grain_kg);
        }
    }
    CHECK(same_before > 10);
    // The finished case keeps no restart files; the import takes it as any other.
    for (const auto& e : fs::directory_iterator(cdir + "/restart"))
        FAIL("a restart file left: " << e.path());
    auto im = run({bin(), "liggghts", "import", dir + "/cut", "--db", dir + "/l.db", "--json"});
    INFO(im.err);
    REQUIRE(im.exit_code == 0);
    CHECK(nlohmann::json::parse(im.out)["cases"][0]["state"] == "imported");
    fs::remove_all(dir);
}

TEST_CASE("a single deck: its manifest says what it does, and its catalog names reach the import") {
    auto dir = test::temp_dir();
    const std::string db = dir + "/l.db";
    REQUIRE(run({bin(), "catalog", "load-paper", "--db", db}).exit_code == 0);
    // A scenario that asks for recycling (the default), which a deck cannot do, and names its
    // grain and aperture.
    std::ofstream(dir + "/s.json") << R"({"d": 2.1, "D": 10, "silo-d": 20, "grains": 400,
        "discharge-s": 1.0, "grain": "glass-2.10", "aperture": "D10.0"})";
    const auto deck = dir + "/deck";
    auto r = run({bin(), "liggghts", "export", dir + "/s.json", deck});
    INFO(r.out << r.err);
    REQUIRE(r.exit_code == 0);
    CHECK_THAT(r.out, Catch::Contains("(its manifest says \"no-recycle\": true)"));
    nlohmann::json m;
    std::ifstream(deck + "/siloflux-export.json") >> m;
    CHECK(m["scenario"]["no-recycle"] == true);
    CHECK(m["scenario"]["grain"] == "glass-2.10");
    CHECK(m["scenario"]["aperture"] == "D10.0");
    // A whole 1.0 s discharge at 3 g/s, as LIGGGHTS prints it.
    const double dt = m["dt_s"];
    const long open = m["open_step"], every = m["print_every"];
    std::string full;
    for (long k = 0; static_cast<double>(k * every) * dt <= 1.0; ++k) {
        const double t = static_cast<double>(k * every) * dt;
        full += fmt::format("{} {:.7g}\n", open + k * every, 0.0041 - 0.003 * t);
    }
    std::ofstream(deck + "/mass.txt") << full;
    r = run({bin(), "liggghts", "import", deck, "--db", db, "--no-pictures", "--json"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    SQLite::Database d(db);
    CHECK(d.execAndGet("SELECT g.name FROM trials t JOIN grains g ON g.id = t.grain_id")
              .getString() == "glass-2.10");
    CHECK(d.execAndGet("SELECT a.name FROM trials t JOIN apertures a ON a.id = t.aperture_id")
              .getString() == "D10.0");
    fs::remove_all(dir);
}

TEST_CASE("liggghts campaign: bad flags and files named, unfinished and failed cases reported") {
    auto dir = test::temp_dir();
    std::ofstream(dir + "/c.json") << tiny_campaign();
    const auto c = dir + "/c.json", out = dir + "/out";
    for (const auto& [args, expect] : std::vector<std::pair<std::vector<std::string>, std::string>>{
             {{"--campaign", c, dir + "/s.json", out}, "give only the folder"},
             {{dir + "/s.json", out, "--ranks", "4"}, "--ranks is a Slurm setting"},
             {{"--campaign", c, out, "--ranks", "0"}, "--ranks must be 1 to 100000"},
             {{"--campaign", c, out, "--time", "soon"}, "not 'soon'"},
             // sbatch's fields below their next unit: M:S, H:M:S, D-H.
             {{"--campaign", c, out, "--time", "25:99"}, "not '25:99': 99 seconds"},
             {{"--campaign", c, out, "--time", "1:60:00"}, "60 minutes"},
             {{"--campaign", c, out, "--time", "1-24"}, "24 hours after the day"},
             {{"--campaign", c, out, "--time", "0"}, "no time at all"},
             {{"--campaign", c, out, "--partition", "a b"}, "not 'a b'"},
             {{"--campaign", dir + "/none.json", out}, "none.json"}}) {
        std::vector<std::string> argv = {bin(), "liggghts", "export"};
        argv.insert(argv.end(), args.begin(), args.end());
        auto r = run(argv);
        INFO(expect << " -> " << r.err);
        CHECK(r.exit_code == 2);
        CHECK(r.err.find(expect) != std::string::npos);
        CHECK_FALSE(fs::exists(out));
    }
    // Each of sbatch's forms is taken as written.
    for (const char* t : {"90", "30:00", "12:00:00", "2-12", "2-12:30", "1-0:00:30"}) {
        const auto o = dir + "/time-" + std::to_string(std::hash<std::string>{}(t));
        auto ok = run({bin(), "liggghts", "export", "--campaign", c, o, "--time", t});
        INFO(t << ": " << ok.err);
        CHECK(ok.exit_code == 0);
        CHECK(read_text(o + "/siloflux-campaign.sbatch")
                  .find(fmt::format("#SBATCH --time={}\n", t)) != std::string::npos);
        fs::remove_all(o);
    }
    std::ofstream(dir + "/bad.json") << R"({"name": "x", "grains": [{"name": "g", "d": 2}],
        "apertures": [8], "base": {"grains": 300, "colour": "blue"}})";
    auto r = run({bin(), "liggghts", "export", "--campaign", dir + "/bad.json", out});
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("colour") != std::string::npos);
    CHECK_FALSE(fs::exists(out));

    REQUIRE(run({bin(), "liggghts", "export", "--campaign", c, out}).exit_code == 0);
    const auto db = dir + "/l.db";
    // The catalog comes from the campaign: no --grain with a campaign folder.
    r = run({bin(), "liggghts", "import", out, "--db", db, "--grain", "glass2"});
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("leave out --grain") != std::string::npos);
    // The first case failed (its log's end is shown), the second has not started.
    std::ofstream(out + "/cases/glass2-D8-r1/failed") << "exit status 1\n";
    std::ofstream(out + "/cases/glass2-D8-r1/log.txt") << "Setting up run ...\nERROR: Lost atoms\n";
    r = run({bin(), "liggghts", "import", out, "--db", db});
    CHECK(r.exit_code == 1);
    CHECK(r.out.find("glass2-D8-r1                 failed") != std::string::npos);
    CHECK(r.out.find("| ERROR: Lost atoms") != std::string::npos);
    CHECK(r.out.find("glass2-D10-r1                unfinished   not started") != std::string::npos);
    // A case marked done whose M(t) is damaged: named, the other cases still dealt with.
    { std::ofstream done(out + "/cases/glass2-D10-r1/done"); }
    std::ofstream(out + "/cases/glass2-D10-r1/mass.txt") << "56100 0.0041\n56287 lots\n";
    r = run({bin(), "liggghts", "import", out, "--db", db});
    CHECK(r.exit_code == 1);
    CHECK(r.out.find("cannot import") != std::string::npos);
    CHECK(r.out.find("mass.txt:2") != std::string::npos);
    auto list = run({bin(), "trials", "list", "--db", db, "--json"});
    CHECK(nlohmann::json::parse(list.out).empty());
    // A manifest whose case list is not its campaign's is refused before anything is read.
    nlohmann::json m;
    std::ifstream(out + "/siloflux-campaign.json") >> m;
    m["cases"][1]["case"] = "glass2-D12-r1";
    std::ofstream(out + "/siloflux-campaign.json") << m.dump();
    r = run({bin(), "liggghts", "import", out, "--db", db});
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("case 2 is listed as") != std::string::npos);
    // Not an export of any kind.
    r = run({bin(), "liggghts", "import", dir, "--db", dir + "/other.db"});
    CHECK(r.exit_code == 2);
    CHECK_FALSE(fs::exists(dir + "/other.db"));
    fs::remove_all(dir);
}

TEST_CASE("the DEM record: written whole from a run, read back the same, a missing field named") {
    analysis::FluxResult q;
    q.ok = true;
    q.Q_kg_s = 0.0123, q.Q_se_kg_s = 1e-4, q.Q_ci95_kg_s = 3e-4;
    q.classification = analysis::FlowClass::steady;
    q.rule = analysis::WindowRule::time;
    q.t0_s = 0.3, q.t1_s = 1.9, q.m0_kg = 0.004, q.m1_kg = 0.024;
    sim::dem::ApertureFields::Result f;
    f.snapshots = 33;
    f.phi_A = 0.31, f.uphi_A = 0.07, f.u_phase_A = 0.21, f.u_area_A = 0.19, f.u_centre = 0.28;
    f.covariance_error = 0.004, f.area_m2 = M_PI / 4 * 1e-4;
    f.r_m = {0, 0.001}, f.phi_r = {0.3, 0.2}, f.u_r = {0.28, 0.2};
    const double g = 9.81, D = 0.010;
    const auto rec = pipeline::DemRecord::from_run(q, f, g, D, 2500, 5.0, 0.03);
    const auto j = rec.to_json();
    // The numbers the figures read, from the fields as they are defined (exact: the same
    // operations).
    CHECK(j["aperture"]["u_phase_A_over_sqrt_gD"].get<double>() == 0.21 / std::sqrt(g * D));
    CHECK(j["aperture"]["u_centre_over_sqrt_gD"].get<double>() == 0.28 / std::sqrt(g * D));
    CHECK(j["aperture"]["flux_from_fields_kg_s"].get<double>() == f.flux_kg_s(2500));
    CHECK(j["Q_interval_kg_s"][0].get<double>() == 0.0123 - 3e-4);
    CHECK(j["window"]["rule"] == "time");
    check_every_field(j);
    // Read back, written again: the same JSON.
    CHECK(pipeline::DemRecord::from_json(j).to_json() == j);
    // A record with a field missing or of the wrong type is refused, the field named.
    auto without = j;
    without["aperture"].erase("phi_A");
    CHECK_THROWS_WITH(pipeline::DemRecord::from_json(without), Catch::Contains("aperture.phi_A"));
    auto wrong = j;
    wrong["window"]["t0_s"] = "soon";
    CHECK_THROWS_WITH(pipeline::DemRecord::from_json(wrong), Catch::Contains("window.t0_s"));
    // A run without a flux: its Q is null, not a number invented.
    q.ok = false;
    const auto none = pipeline::DemRecord::from_run(q, f, g, D, 2500, 5.0, 0.03).to_json();
    CHECK(none["Q_kg_s"].is_null());
    CHECK(none["Q_interval_kg_s"].is_null());
}
