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
    {
        std::ofstream f(dir + "/a.vtp");
        sim::vtk::write_polydata(f, x, v, r);
        std::ofstream g(dir + "/empty.vtp");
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
        CHECK(f["speed"][i].get<double>() ==
              std::sqrt(v[i].x * v[i].x + v[i].y * v[i].y + v[i].z * v[i].z));
    }
    CHECK(frames[1]["points"] == 0);
    // The writer refuses arrays of different lengths rather than writing a file VTK misreads.
    std::ostringstream bad;
    CHECK_THROWS(sim::vtk::write_polydata(bad, x, v, {}));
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
