// The grains as ParaView reads them: siloflux's VTK writer (sim/vtk.hpp) read back by VTK's own
// reader (Debian's python3-vtk9, through tests/vtk_read.py), value for value, and the frames of
// `dem run --dump` checked against the run that wrote them.
#include <fmt/format.h>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <random>
#include <regex>
#include <sstream>
#include <vector>

#include "process.hpp"
#include "sim/vtk.hpp"
#include "skip.hpp"

using namespace siloflux;
using siloflux::test::bin;
using siloflux::test::run;
namespace fs = std::filesystem;

namespace {

// VTK's reader on `path`: its JSON, or nothing when this machine has no VTK for Python.
std::optional<nlohmann::json> vtk_read(const std::string& path, bool values) {
    std::vector<std::string> argv = {"/usr/bin/python3", SILOFLUX_TESTS_DIR "/vtk_read.py", path};
    if (values) argv.emplace_back("--values");
    auto r = run(argv, std::chrono::seconds(120));
    if (r.exit_code == 3) return std::nullopt;
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    return nlohmann::json::parse(r.out);
}

bool have_vtk() { return run({"/usr/bin/python3", "-c", "import vtk"}).exit_code == 0; }

}  // namespace

TEST_CASE("vtk: a frame and its collection read back by VTK's own reader, value for value") {
    if (!have_vtk()) SILOFLUX_SKIP("no VTK for Python (scripts/setup.sh installs python3-vtk9)");
    auto dir = test::temp_dir();
    // Values a text writer can get wrong: thirds, tiny and huge magnitudes, negative zero.
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> u(-1, 1);
    std::vector<sim::dem::Vec3> x, v;
    std::vector<double> r;
    for (int i = 0; i < 50; ++i) {
        x.push_back({u(rng) / 3, u(rng) * 1e-300, u(rng) * 1e12});
        v.push_back({-0.0, u(rng), u(rng) / 7});
        r.push_back(0.001 + 1e-4 * u(rng));
    }
    std::vector<std::int64_t> ids;
    for (int i = 0; i < 50; ++i) ids.push_back(1000 - 7 * i);  // any numbers, in any order
    {
        std::ofstream f(dir + "/a.vtp", std::ios::binary);
        sim::vtk::write_polydata(f, x, v, r, ids);
        std::ofstream n(dir + "/numbered.vtp", std::ios::binary);
        sim::vtk::write_polydata(n, x, v, r);  // no ids given: 1, 2, ...
        std::ofstream g(dir + "/empty.vtp", std::ios::binary);
        sim::vtk::write_polydata(g, {}, {}, {});
        std::ofstream c(dir + "/s.pvd");
        sim::vtk::write_collection(c, {{0.0, "a.vtp"}, {1.0 / 3, "empty.vtp"}});
    }
    auto j = vtk_read(dir + "/s.pvd", true);
    REQUIRE(j);
    const auto& frames = (*j)["frames"];
    REQUIRE(frames.size() == 2);
    CHECK(frames[0]["t"].get<double>() == 0.0);
    CHECK(frames[1]["t"].get<double>() == 1.0 / 3);  // exact: 17 digits round-trip
    const auto& f = frames[0];
    REQUIRE(f["points"] == 50);
    CHECK(f["verts"] == 50);  // one vertex cell a grain: ParaView shows points
    for (std::size_t i = 0; i < x.size(); ++i) {
        INFO("grain " << i);
        CHECK(f["x"][i][0].get<double>() == x[i].x);
        CHECK(f["x"][i][1].get<double>() == x[i].y);
        CHECK(f["x"][i][2].get<double>() == x[i].z);
        CHECK(f["velocity"][i][1].get<double>() == v[i].y);
        CHECK(f["velocity"][i][2].get<double>() == v[i].z);
        CHECK(f["radius"][i].get<double>() == r[i]);
        CHECK(f["id"][i].get<std::int64_t>() == ids[i]);
        CHECK(f["speed"][i].get<double>() ==
              std::sqrt(v[i].x * v[i].x + v[i].y * v[i].y + v[i].z * v[i].z));
    }
    CHECK(frames[1]["points"] == 0);
    auto numbered = vtk_read(dir + "/numbered.vtp", true);
    REQUIRE(numbered);
    for (std::size_t i = 0; i < x.size(); ++i)
        CHECK((*numbered)["id"][i].get<std::int64_t>() == static_cast<std::int64_t>(i) + 1);
    // The writer refuses arrays of different lengths rather than writing a file VTK misreads.
    std::ostringstream bad;
    CHECK_THROWS(sim::vtk::write_polydata(bad, x, v, {}));
    CHECK_THROWS(sim::vtk::write_polydata(bad, x, v, r, {1, 2}));
    fs::remove_all(dir);
}

TEST_CASE("vtk: the silo's walls and base as surfaces ParaView reads") {
    if (!have_vtk()) SILOFLUX_SKIP("no VTK for Python (scripts/setup.sh installs python3-vtk9)");
    auto dir = test::temp_dir();
    {
        std::ofstream f(dir + "/silo.vtp");
        sim::vtk::write_silo(f, 0.05, 0.01, 0.2, 96);
    }
    auto j = vtk_read(dir + "/silo.vtp", false);
    REQUIRE(j);
    CHECK((*j)["points"] == 3 * 96);
    CHECK((*j)["polys"] == 2 * 96);  // a quad of wall and one of base a segment
    const auto& b = (*j)["bounds"];  // x from -R to R, z from the base to the top
    CHECK(b[0].get<double>() == Approx(-0.05).margin(1e-12));
    CHECK(b[1].get<double>() == Approx(0.05).margin(1e-12));
    CHECK(b[4].get<double>() == 0.0);
    CHECK(b[5].get<double>() == 0.2);
    std::ostringstream bad;
    CHECK_THROWS(sim::vtk::write_silo(bad, 0.05, 0.05, 0.2));  // no plate left
    fs::remove_all(dir);
}

TEST_CASE("dem run --dump: a ParaView series of the run, its grains where the run had them") {
    if (!have_vtk()) SILOFLUX_SKIP("no VTK for Python (scripts/setup.sh installs python3-vtk9)");
    auto dir = test::temp_dir();
    const auto dump = dir + "/frames";
    auto r =
        run({bin(),           "dem", "run",      "--grains", "300",       "--d",  "2",
             "--D",           "8",   "--silo-d", "20",       "--fill",    "pack", "--no-recycle",
             "--discharge-s", "0.5", "--dump",   dump,       "--dump-hz", "10",   "--json",
             "--quiet"},
            std::chrono::seconds(300));
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    auto run_json = nlohmann::json::parse(r.out);
    CHECK(run_json["dump"]["frames"] == 6);
    auto j = vtk_read(dump + "/grains.pvd", false);
    REQUIRE(j);
    const auto& frames = (*j)["frames"];
    // The opening and every 0.1 s of the 0.5 s discharge, each at the first sample of M(t) at
    // or after it (samples at 200 Hz: within 5 ms).
    REQUIRE(frames.size() == 6);
    for (std::size_t k = 0; k < frames.size(); ++k) {
        INFO("frame " << k);
        CHECK(frames[k]["t"].get<double>() == Approx(0.1 * static_cast<double>(k)).margin(0.0051));
        CHECK(frames[k]["verts"] == frames[k]["points"]);
        // Every grain of 2 mm, inside the 20 mm cylinder (a contact's overlap: under 2 % of d).
        CHECK(frames[k]["radius_range"][0].get<double>() == 0.001);
        CHECK(frames[k]["radius_range"][1].get<double>() == 0.001);
        CHECK(frames[k]["max_rho_plus_r"].get<double>() < 0.010 + 0.02 * 0.002);
        CHECK(frames[k]["max_speed_error"].get<double>() < 1e-12);
        if (k > 0) CHECK(frames[k]["points"].get<int>() <= frames[k - 1]["points"].get<int>());
    }
    // No recycling: all 300 at the opening, those that did not leave at the end.
    CHECK(frames[0]["points"] == 300);
    CHECK(frames[5]["points"].get<int>() == 300 - run_json["grains_out"].get<int>());
    CHECK(run_json["grains_out"].get<int>() > 0);
    // The walls beside the frames: the 20 mm cylinder, from the base to above the column.
    auto silo = vtk_read(dump + "/" + run_json["dump"]["silo"].get<std::string>(), false);
    REQUIRE(silo);
    CHECK((*silo)["bounds"][1].get<double>() == Approx(0.010).margin(1e-12));
    CHECK((*silo)["bounds"][5].get<double>() > 0.002);
    fs::remove_all(dir);
}

TEST_CASE("dem run --dump: a grain keeps its id from frame to frame, through the spatial sort") {
    if (!have_vtk()) SILOFLUX_SKIP("no VTK for Python (scripts/setup.sh installs python3-vtk9)");
    // 600 grains (the sort starts at 512) and a frame every 5 ms: between two frames a grain
    // moves at most its speed times 5 ms. Were the id a grain's place in memory, the sort would
    // hand it another grain's, centimetres away.
    auto dir = test::temp_dir();
    const auto dump = dir + "/frames";
    auto r =
        run({bin(),           "dem", "run",      "--grains", "600",       "--d",  "2",
             "--D",           "12",  "--silo-d", "20",       "--fill",    "pack", "--no-recycle",
             "--discharge-s", "0.5", "--dump",   dump,       "--dump-hz", "200",  "--json",
             "--quiet"},
            std::chrono::seconds(300));
    INFO(r.err);
    // (0.5 s of 600 grains is too short a discharge for a steady window, which makes the exit
    // status 1: the frames are what this test reads.)
    REQUIRE((r.exit_code == 0 || r.exit_code == 1));
    REQUIRE(nlohmann::json::parse(r.out)["dump"]["frames"].get<int>() == 101);
    auto j = vtk_read(dump + "/grains.pvd", true);
    REQUIRE(j);
    const auto& frames = (*j)["frames"];
    REQUIRE(frames.size() > 50);
    bool reordered = false;  // some frame lists its grains out of id order: a sort happened
    std::size_t followed = 0;
    for (std::size_t k = 0; k < frames.size(); ++k) {
        const auto& f = frames[k];
        std::map<std::int64_t, std::size_t> at;
        for (std::size_t i = 0; i < f["id"].size(); ++i) {
            const auto id = f["id"][i].get<std::int64_t>();
            CHECK((id >= 1 && id <= 600));
            CHECK(at.emplace(id, i).second);  // each id once
            if (i > 0 && id < f["id"][i - 1].get<std::int64_t>()) reordered = true;
        }
        if (k == 0) {
            CHECK(at.size() == 600);
            continue;
        }
        const auto& p = frames[k - 1];
        const double dt = f["t"].get<double>() - p["t"].get<double>();
        double vmax = 0;
        for (const auto* g : {&f, &p})
            for (const auto& s : (*g)["speed"]) vmax = std::max(vmax, s.get<double>());
        std::map<std::int64_t, std::size_t> before;
        for (std::size_t i = 0; i < p["id"].size(); ++i)
            before.emplace(p["id"][i].get<std::int64_t>(), i);
        for (const auto& [id, i] : at) {
            auto b = before.find(id);
            REQUIRE(b != before.end());  // no recycling: a grain present now was present before
            double d2 = 0;
            for (int c = 0; c < 3; ++c) {
                const double dx = f["x"][i][c].get<double>() - p["x"][b->second][c].get<double>();
                d2 += dx * dx;
            }
            // Its speed over the interval, and a margin for its acceleration (g dt^2 / 2 and a
            // collision's kick are far under 0.2 mm at 5 ms).
            CHECK(std::sqrt(d2) <= 1.2 * vmax * dt + 2e-4);
            ++followed;
        }
    }
    CHECK(reordered);
    CHECK(followed > 20000);
    fs::remove_all(dir);
}

TEST_CASE("dem run --dump: the series ends with the end of the discharge") {
    // At 10 frames a second over 1 s, the last sample of M(t) (t = 0.995 s at 200 Hz) comes
    // before the frame of 1.0 s is due: the end is written as a frame of its own.
    auto dir = test::temp_dir();
    const auto dump = dir + "/frames";
    auto r = run({bin(), "dem", "run", "--grains", "300", "--D", "8", "--silo-d", "30",
                  "--discharge-s", "1", "--dump", dump, "--dump-hz", "10", "--json", "--quiet"},
                 std::chrono::seconds(300));
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    std::ifstream pvd(dump + "/grains.pvd");
    std::stringstream text;
    text << pvd.rdbuf();
    std::vector<double> times;
    const std::regex step(R"re(timestep="([^"]+)")re");
    const auto s = text.str();
    for (auto it = std::sregex_iterator(s.begin(), s.end(), step); it != std::sregex_iterator();
         ++it)
        times.push_back(std::stod((*it)[1].str()));
    REQUIRE(times.size() == 11);                        // the opening, then every 0.1 s to the end
    CHECK(times.back() == Approx(1.0).margin(0.0051));  // a sample at 200 Hz: within 5 ms
    CHECK(nlohmann::json::parse(r.out)["dump"]["frames"] == 11);
    fs::remove_all(dir);
}

TEST_CASE("dem run --dump: bad values named, exit code 2") {
    auto dir = test::temp_dir();
    std::ofstream(dir + "/file") << "x";
    for (const auto& [args, expect] : std::vector<std::pair<std::vector<std::string>, std::string>>{
             {{"--dump", dir + "/d", "--dump-hz", "0"}, "--dump-hz must be above 0"},
             {{"--dump", dir + "/d", "--dump-hz", "500"}, "at most --rate-hz (200), not 500"},
             {{"--dump", dir + "/file/d"}, "cannot make the folder"}}) {
        std::vector<std::string> argv = {bin(), "dem", "run", "--grains", "50", "--quiet"};
        argv.insert(argv.end(), args.begin(), args.end());
        auto r = run(argv);
        INFO(expect << " -> " << r.err);
        CHECK(r.exit_code == 2);
        CHECK(r.err.find(expect) != std::string::npos);
    }
    fs::remove_all(dir);
}
