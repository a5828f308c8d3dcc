// analyze --campaign and report on a campaign database: the numbers, the stored record, the
// figures (real PNG and SVG files) and the tables; bad arguments.
#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>
#include <map>

#include "db/analyses.hpp"
#include "pipeline/dem_record.hpp"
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
    for (const char* f :
         {"fig2_flux_vs_D", "fig3c_phi_vs_ratio", "fig4_F_vs_ratio", "figS7_F_vs_ratio"}) {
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

TEST_CASE(
    "a campaign counts each discharge once, never a time-compressed copy, and coverage counts what "
    "it takes") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/copies.db";
    {
        db::Database d(db_path, db::OpenMode::create, db::Durability::normal);
        test::SyntheticCampaign c;
        c.samples = 500;
        c.repeats = 1;
        c.ratio_min = 20;
        c.ratio_max = 30;
        REQUIRE(c.write(d) >= 3);
    }
    auto group_of_trial_1 = [&](const nlohmann::json& j) {
        for (const auto& g : j["groups"])
            for (const auto& id : g["trial_ids"])
                if (id == 1) return g;
        return nlohmann::json();
    };
    auto campaign = [&] {
        auto r = run({bin(), "analyze", "--db", db_path, "--campaign", "--json", "--no-store",
                      "--phi-ff", "0.55"});
        INFO(r.err);
        REQUIRE(r.exit_code == 0);
        return nlohmann::json::parse(r.out);
    };
    const auto before = campaign();
    const int groups = static_cast<int>(before["groups"].size());
    REQUIRE(group_of_trial_1(before)["n"] == 1);
    // Trial 1 replayed twice, exported and imported back, and a copy of it whose clock ran at
    // twice the speed (as `replay --to-pty --speed 2` recorded by acquire gives).
    for (int k = 0; k < 2; ++k)
        REQUIRE(run({bin(), "replay", "--db", db_path, "--trial", "1", "--max"}).exit_code == 0);
    REQUIRE(run({bin(), "trials", "export", "1", "--db", db_path, "--out", dir + "/t1.csv"})
                .exit_code == 0);
    REQUIRE(run({bin(), "import", dir + "/t1.csv", "--db", db_path}).exit_code == 0);
    REQUIRE(run({bin(), "trials", "export", "1", "--db", db_path, "--format", "json", "--out",
                 dir + "/t1.json"})
                .exit_code == 0);
    {
        std::ifstream f(dir + "/t1.json");
        auto j = nlohmann::json::parse(f);
        j["time_scale"] = 2.0;  // (the dashboard's field; the import reads the documents')
        j["documents"]["start"]["time_scale"] = 2.0;
        std::ofstream(dir + "/fast.json") << j.dump();
    }
    REQUIRE(run({bin(), "import", dir + "/fast.json", "--db", db_path}).exit_code == 0);
    const auto after = campaign();
    CHECK(after["groups"].size() == static_cast<std::size_t>(groups));
    CHECK(group_of_trial_1(after)["n"] == 1);  // one discharge, however many copies
    CHECK(group_of_trial_1(after)["Q_mean_kg_s"] == group_of_trial_1(before)["Q_mean_kg_s"]);
    const auto& left = after["left_out"];
    CHECK(left["copies of a discharge counted once (replays, reparses, imports)"] == 3);
    CHECK(left["time-compressed copies (replayed faster and recorded again)"] == 1);
    // Coverage counts what the campaign takes: one good trial for trial 1's pair, not five.
    db::TrialSummary t1;
    {
        db::Database d(db_path, db::OpenMode::existing);
        t1 = db::find_trial(d, "1");
    }
    REQUIRE(run({bin(), "trials", "plan", "--db", db_path, "--grain", t1.grain, "--aperture",
                 t1.aperture, "--repeats", "3"})
                .exit_code == 0);
    auto cov = run({bin(), "trials", "coverage", "--db", db_path, "--json"});
    INFO(cov.err);
    REQUIRE(cov.exit_code == 0);
    auto cj = nlohmann::json::parse(cov.out);
    bool found = false;
    for (const auto& p : cj["pairs"])
        if (p["grain"] == t1.grain && p["aperture"] == t1.aperture) {
            found = true;
            CHECK(p["good"] == 1);
            CHECK(p["missing"] == 2);
        }
    CHECK(found);
    CHECK(cj["left_out"]["copies of a discharge counted once (replays, reparses, imports)"] == 3);
    // A campaign that fails stores nothing: an unknown grain (exit 2), or no phi_ff (exit 1).
    auto stored = [&] {
        db::Database d(db_path, db::OpenMode::existing);
        return d.sql()
            .execAndGet("SELECT count(*) FROM analyses WHERE scope = 'campaign'")
            .getInt();
    };
    const int n0 = stored();
    auto nope = run({bin(), "analyze", "--db", db_path, "--campaign", "--grain", "nope"});
    CHECK(nope.exit_code == 2);
    CHECK_THAT(nope.err, Catch::Contains("unknown grain 'nope'"));
    // One group (trial 1's aperture), none above the D/d threshold: phi_ff cannot be estimated.
    REQUIRE(t1.D_mm);
    auto no_phi =
        run({bin(), "analyze", "--db", db_path, "--campaign", "--D", std::to_string(*t1.D_mm)});
    INFO(no_phi.out << no_phi.err);
    CHECK(no_phi.exit_code == 1);
    CHECK_THAT(no_phi.out + no_phi.err, Catch::Contains("phi_ff"));
    CHECK(stored() == n0);
    fs::remove_all(dir);
}

namespace {

// A text element of PLplot's plain SVG, in page coordinates (y down): where its string starts
// and ends along its baseline, the direction "up" from the baseline, its size and its string.
struct SvgText {
    double x0 = 0, y0 = 0, x1 = 0, y1 = 0, up_x = 0, up_y = 0, size = 0;
    std::string text;
};

// The page's size and every text element of an SVG written by PLplot's `svg` driver: the page
// group flips y (matrix(1 0 0 -1 0 H)), each text has its own matrix(a b c d e f) in it, and its
// characters are written as &#xNN; entities. A string's width is estimated at 0.62 of the size
// a character (wider than the sans-serif digits and letters of these figures).
std::pair<std::pair<double, double>, std::vector<SvgText>> read_svg(const std::string& path) {
    std::ifstream f(path);
    std::string s((std::istreambuf_iterator<char>(f)), {});
    auto attr = [](const std::string& tag, const std::string& name) -> std::string {
        auto p = tag.find(name + "=\"");
        if (p == std::string::npos) return "";
        p += name.size() + 2;
        return tag.substr(p, tag.find('"', p) - p);
    };
    auto svg = s.substr(s.find("<svg"), s.find('>', s.find("<svg")) - s.find("<svg"));
    const auto vb = attr(svg, "viewBox");
    double W = 0, H = 0;
    std::sscanf(vb.c_str(), "%*f %*f %lf %lf", &W, &H);
    std::vector<SvgText> out;
    for (std::size_t p = s.find("<text"); p != std::string::npos; p = s.find("<text", p + 1)) {
        auto close = s.find('>', p);
        auto tag = s.substr(p, close - p);
        double a = 1, b = 0, c = 0, d = -1, e = 0, fy = 0;
        std::sscanf(attr(tag, "transform").c_str(), "matrix(%lf %lf %lf %lf %lf %lf)", &a, &b, &c,
                    &d, &e, &fy);
        const double x = std::stod(attr(tag, "x")), y = std::stod(attr(tag, "y"));
        SvgText t;
        t.size = std::stod(attr(tag, "font-size"));
        // The characters, without the tspans.
        auto end = s.find("</text>", close);
        std::string inner = s.substr(close + 1, end - close - 1);
        bool in_tag = false;
        for (std::size_t k = 0; k < inner.size(); ++k) {
            if (inner[k] == '<') in_tag = true;
            if (!in_tag && inner.compare(k, 3, "&#x") == 0) {
                auto semi = inner.find(';', k);
                t.text +=
                    static_cast<char>(std::stoi(inner.substr(k + 3, semi - k - 3), nullptr, 16));
                k = semi;
            } else if (!in_tag) {
                t.text += inner[k];
            }
            if (inner[k] == '>') in_tag = false;
        }
        // The anchor in page coordinates; the baseline's direction (a, b) flipped to y down.
        const double px = e + a * x + c * y, py = H - (fy + b * x + d * y);
        const double len = std::hypot(a, b), ux = a / len, uy = -b / len;
        const double w = 0.62 * t.size * static_cast<double>(t.text.size());
        const auto anchor = attr(tag, "text-anchor");
        const double back = anchor == "middle" ? w / 2 : anchor == "end" ? w : 0;
        t.x0 = px - back * ux, t.y0 = py - back * uy;
        t.x1 = t.x0 + w * ux, t.y1 = t.y0 + w * uy;
        t.up_x = uy, t.up_y = -ux;  // the baseline turned a quarter turn back
        out.push_back(t);
    }
    return {{W, H}, out};
}

bool is_number(const std::string& s) {
    if (s.empty()) return false;
    char* end = nullptr;
    std::strtod(s.c_str(), &end);
    return end && *end == '\0';
}

}  // namespace

TEST_CASE("report: every figure's axes carry numbers, its text fits the page at 85 mm and 7 pt") {
    auto dir = test::temp_dir();
    auto db_path = dir + "/c.db";
    {
        db::Database d(db_path, db::OpenMode::create, db::Durability::normal);
        test::SyntheticCampaign c;
        c.samples = 300;
        c.repeats = 2;
        c.noise_rel = 0.01;
        REQUIRE(c.write(d) > 20);
        // The glass-1.15 trials as simulated ones: a DEM record each, with aperture fields
        // near the paper's (S.V: <u_z>_A / sqrt(gD) = 1 - (D/d)^-0.63; u_c 1.25 x that).
        SQLite::Statement q(d.sql(),
                            "SELECT t.id, a.D_mm / g.d_mm FROM trials t JOIN grains g ON "
                            "g.id = t.grain_id JOIN apertures a ON a.id = t.aperture_id WHERE "
                            "g.name = 'glass-1.15'");
        int simulated = 0;
        while (q.executeStep()) {
            const double x = q.getColumn(1).getDouble(), u = 1 - std::pow(x, -0.63);
            pipeline::DemRecord res;
            res.classification = analysis::FlowClass::steady;
            res.D_over_d = x;
            res.aperture.u_phase_A_over_sqrt_gD = u;
            res.aperture.u_centre_over_sqrt_gD = 1.25 * u;
            res.aperture.phi_A = 0.56 * (1 - std::exp(-x / 13)) / u;
            db::store_analysis_record(d, {0, db::AnalysisScope::trial, q.getColumn(0).getInt64(),
                                          "dem", "1", "{}", res.to_json().dump(), ""});
            ++simulated;
        }
        REQUIRE(simulated > 10);
    }
    // One grain, whose D/d spans less than a decade (the axes that had no labels at all); then
    // every grain, glass-1.15's groups as simulations, for the DEM's figures.
    REQUIRE(run({bin(), "report", "--db", db_path, "--out", dir + "/one", "--grain", "glass-2.10"})
                .exit_code == 0);
    auto rep = run({bin(), "report", "--db", db_path, "--out", dir + "/all", "--no-trials"});
    INFO(rep.err);
    REQUIRE(rep.exit_code == 0);
    for (const char* f :
         {"fig2_flux_vs_D", "fig3a_uz_vs_ratio", "fig3c_phi_vs_ratio", "fig4_F_vs_ratio",
          "figS3_uc_uz_vs_ratio", "figS4_phi_vs_ratio", "figS7_F_vs_ratio"}) {
        INFO(f);
        CHECK(fs::exists(dir + "/all/" + f + ".svg"));
        CHECK(fs::exists(dir + "/all/" + f + ".png"));
    }
    std::vector<std::string> figures;
    for (const char* sub : {"/one", "/all"})
        for (const auto& e : fs::directory_iterator(dir + sub))
            if (e.path().extension() == ".svg") figures.push_back(e.path().string());
    REQUIRE(figures.size() >= 14);
    for (const auto& svg : figures) {
        INFO(svg);
        auto [page, texts] = read_svg(svg);
        // 85 mm wide: a point is page width / 241 (85 mm = 241 pt).
        const double pt = page.first / (85 / 25.4 * 72);
        int numbers_low = 0, numbers_left = 0;
        std::map<long, int> on_baseline, right_edge;
        for (const auto& t : texts) {
            INFO("'" << t.text << "' from (" << t.x0 << ", " << t.y0 << ") to (" << t.x1 << ", "
                     << t.y1 << "), size " << t.size << ", page " << page.first << " x "
                     << page.second);
            CHECK(t.size >= 7 * pt);
            // The string's box (its baseline, and a size above it) on the page.
            for (double up : {0.0, t.size})
                for (auto [x, y] : {std::pair{t.x0, t.y0}, std::pair{t.x1, t.y1}}) {
                    CHECK(x + up * t.up_x >= -0.5);
                    CHECK(x + up * t.up_x <= page.first + 0.5);
                    CHECK(y + up * t.up_y >= -0.5);
                    CHECK(y + up * t.up_y <= page.second + 0.5);
                }
            // A number on a horizontal baseline: a tick label.
            if (is_number(t.text) && std::abs(t.y1 - t.y0) < 1e-6) {
                ++on_baseline[std::lround(t.y0)];  // the x axis's share a baseline
                ++right_edge[std::lround(t.x1)];   // the y axis's end at the axis
            }
        }
        for (const auto& [y, n] : on_baseline) numbers_low = std::max(numbers_low, n);
        for (const auto& [x, n] : right_edge) numbers_left = std::max(numbers_left, n);
        CHECK(numbers_low >= 2);
        CHECK(numbers_left >= 2);
    }
    // SILOFLUX_KEEP_REPORT=DIR keeps the figures for a look.
    if (const char* keep = std::getenv("SILOFLUX_KEEP_REPORT"))
        fs::copy(dir, keep, fs::copy_options::recursive);
    fs::remove_all(dir);
}
