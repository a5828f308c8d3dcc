// Saved DEM states. Packings (pipeline/packing.hpp): `dem fill --save` makes one, `dem run
// --packing` opens any aperture in it: the same M(t), bit for bit, as filling and opening in one
// run; two apertures from the same grains; every file or flag that does not fit refused by name.
// Checkpoints (`dem run --checkpoint`, `--resume`): a run killed at a random moment and resumed
// gives the M(t) and aperture fields of the run without a break, byte for byte.
#include <fmt/format.h>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "pipeline/dem_runner.hpp"
#include "pipeline/errors.hpp"
#include "process.hpp"
#include "skip.hpp"

using namespace siloflux;
using siloflux::test::bin;
using siloflux::test::run;
namespace fs = std::filesystem;

namespace {

std::string read_bytes(const std::string& path) {
    std::ifstream f(path, std::ios::binary);
    std::stringstream s;
    s << f.rdbuf();
    return s.str();
}

// 600 packed grains of 2 mm in a 16 mm silo, seed 3, falling 0.5 s before they settle: a
// packing of a second or two (the sanitizer build of CI runs these too).
const std::vector<std::string> grains = {"--grains", "600",      "--d",    "2",      "--silo-d",
                                         "16",       "--fall-s", "0.5",    "--fill", "pack",
                                         "--seed",   "3",        "--quiet"};

test::Result dem(const std::string& sub, std::vector<std::string> args) {
    std::vector<std::string> argv = {bin(), "dem", sub};
    argv.insert(argv.end(), grains.begin(), grains.end());
    argv.insert(argv.end(), args.begin(), args.end());
    return run(argv, std::chrono::seconds(300));
}

}  // namespace

TEST_CASE("a packing opened with an aperture gives the M(t) of filling and opening in one run") {
    auto dir = test::temp_dir();
    auto saved = dem("fill", {"--save", dir + "/p.pack", "--json"});
    INFO(saved.err);
    REQUIRE(saved.exit_code == 0);
    const auto header = nlohmann::json::parse(saved.out);
    CHECK(header["made_with"]["grains"] == 600);
    CHECK(header["made_with"]["seed"] == 3);
    CHECK(header["made_with"]["fill"] == "pack");
    CHECK(header["state_bytes"].get<std::size_t>() > 600 * 100);
    CHECK_FALSE(fs::exists(dir + "/p.pack.partial"));
    // One run that fills and opens; the same run opened from the packing, on one thread and on
    // two (the DEM's sums do not depend on the threads); M(t) compared byte for byte.
    auto one = dem("run", {"--D", "10", "--discharge-s", "0.4", "--out", dir + "/one"});
    INFO(one.err);
    REQUIRE(one.exit_code == 0);
    for (const char* threads : {"1", "2"}) {
        INFO("threads " << threads);
        const auto out = dir + "/packed-" + threads;
        auto two = dem("run", {"--D", "10", "--discharge-s", "0.4", "--packing", dir + "/p.pack",
                               "--threads", threads, "--out", out, "--json"});
        INFO(two.err);
        REQUIRE(two.exit_code == 0);
        CHECK(read_bytes(out + "/mass_out.csv") == read_bytes(dir + "/one/mass_out.csv"));
        const auto j = nlohmann::json::parse(two.out);
        CHECK(j["packing"]["file"] == dir + "/p.pack");
        CHECK(j["fill_s_simulated"] == header["fill_s_simulated"]);
    }
    fs::remove_all(dir);
}

TEST_CASE("a packing saved in the first layout (with each grain's 1/m and 1/I) still opens") {
    // tests/fixtures/packing/layout1-80-grains.pack: made by siloflux before the state's layout 2
    // (which no longer saves 1/m and 1/I, as they follow from m and r), with these flags.
    const std::string fixture =
        std::string(SILOFLUX_TESTS_DIR) + "/fixtures/packing/layout1-80-grains.pack";
    const std::vector<std::string> flags = {
        "--grains", "80",     "--d", "2",       "--silo-d", "12", "--fall-s",      "0.4", "--fill",
        "pack",     "--seed", "5",   "--quiet", "--D",      "8",  "--discharge-s", "0.4"};
    auto dem_run = [&](std::vector<std::string> args) {
        std::vector<std::string> argv = {bin(), "dem", "run"};
        argv.insert(argv.end(), flags.begin(), flags.end());
        argv.insert(argv.end(), args.begin(), args.end());
        return run(argv, std::chrono::seconds(120));
    };
    auto dir = test::temp_dir();
    auto old = dem_run({"--packing", fixture, "--out", dir + "/old"});
    INFO(old.err);
    REQUIRE(old.exit_code == 0);
    const auto opened = read_bytes(dir + "/old/mass_out.csv");
    REQUIRE(std::count(opened.begin(), opened.end(), '\n') > 50);  // (0.4 s at 200 Hz)
    // Bit for bit the M(t) of filling and opening in one run, as with a packing of today's
    // layout (the first test case): the skipped arrays were read in their place. The fixture's
    // grains were stepped by the release build's hot loops, their x86-64-v3 copy (hot.hpp), so
    // only an optimized GCC build without sanitizers, on such a processor, gives its bits again:
    // the sanitized build's instrumented loops and an unoptimized build round differently (the
    // sanitized one was seen to).
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__OPTIMIZE__) && \
    !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
    const bool same_arithmetic = __builtin_cpu_supports("x86-64-v3") != 0;
#else
    const bool same_arithmetic = false;
#endif
    if (!same_arithmetic) {
        fs::remove_all(dir);
        SILOFLUX_SKIP(
            "the bit-for-bit half needs the arithmetic the fixture was made with (an "
            "optimized GCC build without sanitizers, AVX2 and FMA); the packing opened");
    }
    auto fresh = dem_run({"--out", dir + "/fresh"});
    INFO(fresh.err);
    REQUIRE(fresh.exit_code == 0);
    CHECK(opened == read_bytes(dir + "/fresh/mass_out.csv"));
    fs::remove_all(dir);
}

TEST_CASE("two apertures opened in one packing start from the same grains") {
    auto dir = test::temp_dir();
    REQUIRE(dem("fill", {"--save", dir + "/p.pack"}).exit_code == 0);
    for (const char* D : {"8", "12"}) {
        auto r = dem("run", {"--D", D, "--discharge-s", "0.2", "--packing", dir + "/p.pack",
                             "--dump", dir + "/D" + D, "--dump-hz", "10"});
        INFO(r.err);
        // (0.2 s is too short a discharge for a steady window: exit status 1 is the flux's; the
        // frames are what this test reads.)
        REQUIRE((r.exit_code == 0 || r.exit_code == 1));
    }
    // The frame at the opening: every grain's id, position, velocity and radius, byte for byte.
    const auto a = read_bytes(dir + "/D8/grains_000000.vtp"),
               b = read_bytes(dir + "/D12/grains_000000.vtp");
    REQUIRE(a.size() > 600 * 24);
    CHECK(a == b);
    // And the next frame differs: the apertures do.
    CHECK(read_bytes(dir + "/D8/grains_000001.vtp") != read_bytes(dir + "/D12/grains_000001.vtp"));
    fs::remove_all(dir);
}

TEST_CASE("a packing that does not fit the run, or is not whole, is refused by name") {
    auto dir = test::temp_dir();
    const auto pack = dir + "/p.pack";
    REQUIRE(dem("fill", {"--save", pack}).exit_code == 0);
    const auto bytes = read_bytes(pack);
    std::ofstream(dir + "/short.pack", std::ios::binary) << bytes.substr(0, bytes.size() - 1000);
    auto damaged = bytes;
    damaged[damaged.size() - 5000] ^= 0x10;
    std::ofstream(dir + "/damaged.pack", std::ios::binary) << damaged;
    std::ofstream(dir + "/text.pack") << "t_s,mass_out_kg\n0,0\n";
    auto other = [&](std::vector<std::string> flags) {
        // The run's own grain flags, one of them changed: run as `dem run` is given them.
        std::vector<std::string> argv = {bin(), "dem", "run",       "--quiet",
                                         "--D", "10",  "--packing", pack};
        argv.insert(argv.end(), flags.begin(), flags.end());
        return run(argv, std::chrono::seconds(60));
    };
    const std::vector<std::string> base = {"--grains", "600",  "--silo-d", "16",
                                           "--fill",   "pack", "--fall-s", "0.5"};
    auto with = [&](std::vector<std::string> v) {
        std::vector<std::string> out = base;
        out.insert(out.end(), v.begin(), v.end());
        return out;
    };
    const std::vector<std::pair<std::vector<std::string>, std::string>> cases = {
        {with({"--d", "2.5", "--seed", "3"}), "was made with --d 2, and this run has --d 2.5"},
        {with({"--d", "2", "--seed", "4"}), "was made with --seed 3, and this run has --seed 4"},
        {with({"--d", "2", "--seed", "3", "--mu-s", "0.4"}),
         "--mu-s 0.5, and this run has --mu-s 0.4"},
        {{"--grains", "700", "--d", "2", "--silo-d", "16", "--fill", "pack", "--fall-s", "0.5",
          "--seed", "3"},
         "--grains 600, and this run has --grains 700"},
        {{"--grains", "600", "--d", "2", "--silo-d", "16", "--fall-s", "0.5", "--seed", "3"},
         "--fill pack, and this run has --fill rain"},
    };
    for (const auto& [flags, expect] : cases) {
        auto r = other(flags);
        INFO(expect << " -> " << r.err);
        CHECK(r.exit_code == 2);
        CHECK_THAT(r.err, Catch::Contains(expect));
    }
    const auto same = with({"--d", "2", "--seed", "3"});
    for (const auto& [file, expect] : std::vector<std::pair<std::string, std::string>>{
             {dir + "/short.pack", "is truncated: "},
             {dir + "/damaged.pack", "is damaged: its checksum does not match"},
             {dir + "/text.pack", "is not a packing"},
             {dir + "/none.pack", "cannot open it: No such file or directory"}}) {
        std::vector<std::string> argv = {bin(), "dem", "run",       "--quiet",
                                         "--D", "10",  "--packing", file};
        argv.insert(argv.end(), same.begin(), same.end());
        auto r = run(argv);
        INFO(expect << " -> " << r.err);
        CHECK(r.exit_code == 2);
        CHECK_THAT(r.err, Catch::Contains(expect));
    }
    // --save where nothing can be written, or onto a folder: refused before the fill, nothing
    // left behind.
    for (const auto& [target, expect] : std::vector<std::pair<std::string, std::string>>{
             {dir + "/no/such/folder/p.pack", "cannot write there"}, {dir, "is a folder"}}) {
        auto r = dem("fill", {"--save", target});
        INFO(r.err);
        CHECK(r.exit_code == 2);
        CHECK_THAT(r.err, Catch::Contains(expect));
    }
    CHECK_FALSE(fs::exists(dir + "/no"));
    // A discharge's flags given to fill: refused by name (a packing opens with any aperture),
    // nothing written.
    for (const auto& [flag, value] : std::vector<std::pair<std::string, std::string>>{
             {"--D", "10"}, {"--discharge-s", "3"}, {"--snapshot-hz", "20"}}) {
        auto r = dem("fill", {flag, value, "--save", dir + "/flagged.pack"});
        INFO(r.err);
        CHECK(r.exit_code == 2);
        CHECK_THAT(r.err, Catch::Contains(flag + " is for dem run"));
    }
    auto r = dem("fill", {"--no-recycle", "--save", dir + "/flagged.pack"});
    CHECK(r.exit_code == 2);
    CHECK_FALSE(fs::exists(dir + "/flagged.pack"));
    // The scenario key of the same name.
    pipeline::DemArgs a;
    a.from_json({{"packing", "p.pack"}}, "s.json");
    CHECK(a.packing == "p.pack");
    CHECK(a.to_json()["packing"] == "p.pack");
    CHECK_THROWS_AS(a.from_json({{"packing", 3}}, "s.json"), pipeline::BadInput);
    fs::remove_all(dir);
}

TEST_CASE("a run killed at a random moment and resumed from its checkpoint ends as if unbroken") {
    auto dir = test::temp_dir();
    const auto pack = dir + "/p.pack";
    REQUIRE(dem("fill", {"--save", pack}).exit_code == 0);
    const std::vector<std::string> open = {"--D", "10", "--discharge-s", "1.2", "--packing", pack};
    auto with = [&](std::vector<std::string> more) {
        auto v = open;
        v.insert(v.end(), more.begin(), more.end());
        return v;
    };
    auto whole = dem("run", with({"--out", dir + "/whole", "--json"}));
    INFO(whole.err);
    REQUIRE(whole.exit_code == 0);
    // Killed (SIGKILL: no handler runs) 0 to 1 s after its first checkpoint; checkpoints
    // every 0.2 s of wall time, so the kill falls anywhere in an interval, or in a write.
    const auto ck = dir + "/run.checkpoint";
    std::random_device rd;
    const double delay = std::uniform_real_distribution<double>(0.0, 1.0)(rd);
    std::string cmd = bin() + " dem run";
    for (const auto& g : grains) cmd += " " + g;
    for (const auto& o : open) cmd += " " + o;
    cmd += fmt::format(
        " --out {0}/cut --checkpoint {1} --checkpoint-every-s 0.2 > /dev/null 2>&1 & p=$!; "
        "until [ -f {1} ]; do sleep 0.02; done; sleep {2:.3f}; kill -9 $p; wait $p; echo $?",
        dir, ck, delay);
    auto killed = run({"/bin/bash", "-c", cmd}, std::chrono::seconds(300));
    INFO("killed " << delay << " s after the first checkpoint: " << killed.out << killed.err);
    REQUIRE(killed.out == "137\n");  // (if the run ended before the kill, the delay was too long)
    REQUIRE(fs::exists(ck));
    CHECK_FALSE(fs::exists(dir + "/cut/mass_out.csv"));
    // Flags of the run's own with --resume are refused: the run is the checkpoint's.
    auto bad = run({bin(), "dem", "run", "--resume", ck, "--D", "12", "--quiet"});
    CHECK(bad.exit_code == 2);
    CHECK_THAT(bad.err, Catch::Contains("--D with --resume: the run's flags are the checkpoint's"));
    auto resumed =
        run({bin(), "dem", "run", "--resume", ck, "--out", dir + "/cut", "--json", "--quiet"},
            std::chrono::seconds(300));
    INFO(resumed.err);
    REQUIRE(resumed.exit_code == 0);
    CHECK(read_bytes(dir + "/cut/mass_out.csv") == read_bytes(dir + "/whole/mass_out.csv"));
    const auto a = nlohmann::json::parse(whole.out), b = nlohmann::json::parse(resumed.out);
    CHECK(a["aperture"] == b["aperture"]);  // every field and profile, to the last bit
    CHECK(a["Q_kg_s"] == b["Q_kg_s"]);
    CHECK(a["steps"] == b["steps"]);
    CHECK_FALSE(fs::exists(ck));  // a run that ended keeps no checkpoint
    // A damaged or truncated checkpoint is refused by name.
    std::ofstream(dir + "/bad.checkpoint") << "siloflux dem checkpoint\n{\"format\": 1}\n";
    auto damaged = run({bin(), "dem", "run", "--resume", dir + "/bad.checkpoint", "--quiet"});
    CHECK(damaged.exit_code == 2);
    CHECK_THAT(damaged.err, Catch::Contains("its header is damaged"));
    fs::remove_all(dir);
}
