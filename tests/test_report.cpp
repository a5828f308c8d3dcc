// analyze --campaign and report on a campaign database: the numbers, the stored record, the
// figures (real PNG and SVG files) and the tables; bad arguments.
#include <SQLiteCpp/Statement.h>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>

#include "process.hpp"
#include "synthetic_campaign.hpp"

using namespace siloflux;
using test::bin;
using test::run;
namespace fs = std::filesystem;

namespace {
// "A,B" for the first campaign analysis and the one after it.
std::string fmt_ids(std::int64_t id, const std::string& sep = ",") {
    return std::to_string(id) + sep + std::to_string(id + 1);
}
std::string head(const std::string& path, std::size_t n) {
    std::ifstream f(path, std::ios::binary);
    std::string s(n, '\0');
    f.read(s.data(), static_cast<std::streamsize>(n));
    return s;
}
}  // namespace

TEST_CASE("analyze --campaign and report on a synthetic campaign") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/c.db";
    {
        db::Database d(db_path, db::OpenMode::create, db::Durability::normal);
        test::SyntheticCampaign c;
        c.samples = 500;  // 50 s at 10 Hz: the mass or the time window fits every trial
        c.repeats = 2;
        c.noise_rel = 0.01;
        REQUIRE(c.write(d) > 100);
    }
    auto r = run({bin(), "analyze", "--db", db_path, "--campaign", "--json"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    auto j = nlohmann::json::parse(r.out);
    CHECK(j["ok"] == true);
    // The default phi_ff: the groups above D/d 50, corrected for the bias of their plain mean.
    CHECK_THAT(j["phi_ff"]["method"].get<std::string>(),
               Catch::StartsWith("D/d > 50, bias-corrected (n = "));
    CHECK(j["phi_ff"]["value"].get<double>() == Approx(0.55).margin(0.01));
    // Generated with phi_ff = 0.55, n = 13 and 1 % scatter: the joint fit recovers both
    // (bounds as in the analysis tests, looser for the smaller campaign: 0.01 and 1.0).
    CHECK(j["phi_ff"]["joint_fit"]["phi_ff"].get<double>() == Approx(0.55).margin(0.01));
    CHECK(j["phi_ff"]["joint_fit"]["n"].get<double>() == Approx(13).margin(1.0));
    CHECK(j["phi_ff"]["large_D"]["bias_low_by"].get<double>() > 0);
    CHECK(j["laws"].size() == 5);
    CHECK(j["laws"][0]["law"] == "exponential");
    CHECK(j["laws"][0]["published"]["params"]["n"] == 13.0);
    CHECK(j["saturation"]["beverloo_4Cphib_over_pi_phiff"].get<double>() > 0.7);
    std::int64_t id = j["analysis_id"];
    {
        db::Database d(db_path, db::OpenMode::existing);
        SQLite::Statement q(d.sql(), "SELECT scope, method FROM analyses WHERE id = ?");
        q.bind(1, id);
        REQUIRE(q.executeStep());
        CHECK(q.getColumn(0).getString() == "campaign");
    }
    // A second run adds a record and keeps the first.
    REQUIRE(run({bin(), "analyze", "--db", db_path, "--campaign", "--window-kg", "0.3,1.5"})
                .exit_code == 0);
    {
        db::Database d(db_path, db::OpenMode::existing);
        CHECK(
            d.sql().execAndGet("SELECT count(*) FROM analyses WHERE scope = 'campaign'").getInt() ==
            2);
    }
    // The two analyses side by side.
    auto cmp =
        run({bin(), "report", "--db", db_path, "--out", dir + "/cmp", "--compare", fmt_ids(id)});
    INFO(cmp.err);
    REQUIRE(cmp.exit_code == 0);
    std::ifstream cf(dir + "/cmp/compare-" + fmt_ids(id, "-") + ".md");
    std::string ctext((std::istreambuf_iterator<char>(cf)), {});
    CHECK(ctext.find("[0.3,1.5]") != std::string::npos);
    CHECK(ctext.find("| exponential | n |") != std::string::npos);
    CHECK(run({bin(), "report", "--db", db_path, "--out", dir + "/cmp", "--compare", "1,999"})
              .exit_code == 2);
    CHECK(run({bin(), "report", "--db", db_path, "--out", dir + "/cmp", "--compare", "x"})
              .exit_code == 2);
    // Filters narrow the campaign; given phi_ff is said.
    auto small = run({bin(), "analyze", "--db", db_path, "--campaign", "--json", "--no-store",
                      "--ratio-max", "40", "--phi-ff", "0.56"});
    REQUIRE(small.exit_code == 0);
    auto sj = nlohmann::json::parse(small.out);
    CHECK(sj["phi_ff"]["method"] == "given");
    for (const auto& g : sj["groups"]) CHECK(g["ratio"].get<double>() <= 40.0);

    auto out = dir + "/report";
    auto rep = run({bin(), "report", "--db", db_path, "--out", out, "--grain", "glass-1.15"});
    INFO(rep.err);
    REQUIRE(rep.exit_code == 0);
    for (const char* f : {"flux_vs_D", "phi_vs_ratio", "F_vs_ratio"}) {
        auto png = out + "/" + f + ".png", svg = out + "/" + f + ".svg";
        REQUIRE(fs::exists(png));
        CHECK(head(png, 8) == "\x89PNG\r\n\x1a\n");
        CHECK(fs::file_size(png) > 5000);
        CHECK(head(svg, 200).find("<svg") != std::string::npos);
    }
    CHECK(fs::exists(out + "/trial-1.png") == false);  // trial 1 is not glass-1.15
    std::size_t trial_figs = 0;
    for (const auto& e : fs::directory_iterator(out))
        trial_figs +=
            e.path().filename().string().rfind("trial-", 0) == 0 && e.path().extension() == ".png";
    CHECK(trial_figs > 10);
    std::ifstream md(out + "/parameters.md");
    std::string table((std::istreambuf_iterator<char>(md)), {});
    CHECK(table.find("| exponential | n |") != std::string::npos);
    CHECK(table.find("published") != std::string::npos);
    std::ifstream csv(out + "/parameters.csv");
    std::string header;
    std::getline(csv, header);
    CHECK(header == "law,parameter,fitted,se,published,rmse_F_fitted,rmse_F_published");

    // Bad arguments: named, exit code 2.
    struct Case {
        std::vector<std::string> args;
        std::string needle;
    };
    for (const auto& c : std::vector<Case>{
             {{"analyze", "--db", db_path}, "--campaign"},
             {{"analyze", "--db", db_path, "--campaign", "--trial", "1"}, "--campaign"},
             {{"analyze", "--db", db_path, "--campaign", "--phi-ff", "1.4"}, "1.4"},
             {{"analyze", "--db", db_path, "--campaign", "--ratio-min", "-3"}, "-3"},
             {{"analyze", "--db", db_path, "--campaign", "--threshold", "0"}, "threshold"},
             {{"report", "--db", db_path, "--out", out, "--window-kg", "2,1"}, "mass window"},
             {{"report", "--db", db_path}, "--out"},
         }) {
        std::vector<std::string> argv{bin()};
        argv.insert(argv.end(), c.args.begin(), c.args.end());
        auto res = run(argv);
        INFO(c.needle << ": " << res.err);
        CHECK(res.exit_code == 2);
        CHECK(res.err.find(c.needle) != std::string::npos);
    }
    fs::remove_all(dir);
}
