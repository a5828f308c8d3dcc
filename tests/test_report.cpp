// analyze --campaign and report on a campaign database: the numbers, the stored record, the
// figures (real PNG and SVG files) and the tables; bad arguments.
#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <zlib.h>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "analysis/profiles.hpp"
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
    CHECK_THAT(no_phi.out + no_phi.err, Catch::Contains("phi_ff has to be given (for example "
                                                        "--phi-ff 0.56"));
    CHECK(stored() == n0);
    fs::remove_all(dir);
}

namespace {

// A text element of PLplot's plain SVG, in page coordinates (y down): where its string starts
// and ends along its baseline, the direction "up" from the baseline, its size, its string
// (UTF-8, sub- and superscripts run in) and where in the file it is.
struct SvgText {
    double x0 = 0, y0 = 0, x1 = 0, y1 = 0, up_x = 0, up_y = 0, size = 0;
    std::string text;
    std::size_t at = 0;
};

// A polyline, in page coordinates (y down): its stroke, width, fill and points.
struct SvgLine {
    std::string stroke, fill;
    double width = 0;
    std::vector<std::pair<double, double>> pts;
    std::size_t at = 0;
    double length() const {
        double l = 0;
        for (std::size_t i = 1; i < pts.size(); ++i)
            l += std::hypot(pts[i].first - pts[i - 1].first, pts[i].second - pts[i - 1].second);
        return l;
    }
    // A closed outline no wider than 2 mm: a marker (a disc, circle, square or triangle).
    bool marker(double px_per_mm) const {
        if (pts.size() < 4 || pts.front() != pts.back()) return false;
        auto [x0, x1, y0, y1] = box();
        return std::max(x1 - x0, y1 - y0) < 2 * px_per_mm;
    }
    std::array<double, 4> box() const {
        double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
        for (auto [x, y] : pts)
            x0 = std::min(x0, x), x1 = std::max(x1, x), y0 = std::min(y0, y), y1 = std::max(y1, y);
        return {x0, x1, y0, y1};
    }
    std::pair<double, double> centre() const {
        auto [x0, x1, y0, y1] = box();
        return {(x0 + x1) / 2, (y0 + y1) / 2};
    }
};

struct SvgPage {
    std::string width, height;  // the <svg> element's attributes
    double W = 0, H = 0;        // its viewBox
    std::vector<SvgText> texts;
    std::vector<SvgLine> lines;
};

void append_utf8(std::string& out, unsigned cp) {
    if (cp < 0x80) {
        out += static_cast<char>(cp);
    } else if (cp < 0x800) {
        out += static_cast<char>(0xc0 | (cp >> 6));
        out += static_cast<char>(0x80 | (cp & 0x3f));
    } else {
        out += static_cast<char>(0xe0 | (cp >> 12));
        out += static_cast<char>(0x80 | ((cp >> 6) & 0x3f));
        out += static_cast<char>(0x80 | (cp & 0x3f));
    }
}

// The page's size, every text element and every polyline of an SVG written by PLplot's `svg`
// driver: the page group flips y (matrix(1 0 0 -1 0 H)), each text has its own matrix(a b c d e
// f) in it, and its characters are written as &#xNN; entities. A string's width is estimated at
// 0.62 of the size a character (wider than the sans-serif digits and letters of these figures).
SvgPage read_svg(const std::string& path) {
    std::ifstream f(path);
    std::string s((std::istreambuf_iterator<char>(f)), {});
    auto attr = [](const std::string& tag, const std::string& name) -> std::string {
        auto p = tag.find(name + "=\"");
        if (p == std::string::npos) return "";
        p += name.size() + 2;
        return tag.substr(p, tag.find('"', p) - p);
    };
    SvgPage page;
    auto svg = s.substr(s.find("<svg"), s.find('>', s.find("<svg")) - s.find("<svg"));
    page.width = attr(svg, "width");
    page.height = attr(svg, "height");
    std::sscanf(attr(svg, "viewBox").c_str(), "%*f %*f %lf %lf", &page.W, &page.H);
    const double H = page.H;
    for (std::size_t p = s.find("<text"); p != std::string::npos; p = s.find("<text", p + 1)) {
        auto close = s.find('>', p);
        auto tag = s.substr(p, close - p);
        double a = 1, b = 0, c = 0, d = -1, e = 0, fy = 0;
        std::sscanf(attr(tag, "transform").c_str(), "matrix(%lf %lf %lf %lf %lf %lf)", &a, &b, &c,
                    &d, &e, &fy);
        const double x = std::stod(attr(tag, "x")), y = std::stod(attr(tag, "y"));
        SvgText t;
        t.at = p;
        t.size = std::stod(attr(tag, "font-size"));
        // The characters, without the tspans.
        auto end = s.find("</text>", close);
        std::string inner = s.substr(close + 1, end - close - 1);
        bool in_tag = false;
        std::size_t chars = 0;
        for (std::size_t k = 0; k < inner.size(); ++k) {
            if (inner[k] == '<') in_tag = true;
            if (!in_tag && inner.compare(k, 3, "&#x") == 0) {
                auto semi = inner.find(';', k);
                append_utf8(t.text, static_cast<unsigned>(std::stoul(
                                        inner.substr(k + 3, semi - k - 3), nullptr, 16)));
                ++chars;
                k = semi;
            } else if (!in_tag) {
                t.text += inner[k];
                ++chars;
            }
            if (inner[k] == '>') in_tag = false;
        }
        // The anchor in page coordinates; the baseline's direction (a, b) flipped to y down.
        const double px = e + a * x + c * y, py = H - (fy + b * x + d * y);
        const double len = std::hypot(a, b), ux = a / len, uy = -b / len;
        const double w = 0.62 * t.size * static_cast<double>(chars);
        const auto anchor = attr(tag, "text-anchor");
        const double back = anchor == "middle" ? w / 2 : anchor == "end" ? w : 0;
        t.x0 = px - back * ux, t.y0 = py - back * uy;
        t.x1 = t.x0 + w * ux, t.y1 = t.y0 + w * uy;
        t.up_x = uy, t.up_y = -ux;  // the baseline turned a quarter turn back
        page.texts.push_back(t);
    }
    for (std::size_t p = s.find("<polyline"); p != std::string::npos;
         p = s.find("<polyline", p + 1)) {
        auto tag = s.substr(p, s.find("/>", p) - p);
        SvgLine l;
        l.at = p;
        l.stroke = attr(tag, "stroke");
        l.fill = attr(tag, "fill");
        l.width = std::stod(attr(tag, "stroke-width"));
        std::istringstream pts(attr(tag, "points"));
        double x = 0, y = 0;
        char comma = 0;
        while (pts >> x >> comma >> y) l.pts.emplace_back(x, H - y);
        page.lines.push_back(l);
    }
    return page;
}

bool is_number(const std::string& s) {
    if (s.empty()) return false;
    char* end = nullptr;
    std::strtod(s.c_str(), &end);
    return end && *end == '\0';
}

std::string read_all(const std::string& path) {
    std::ifstream f(path, std::ios::binary);
    return {std::istreambuf_iterator<char>(f), {}};
}

std::uint32_t be32(const std::string& s, std::size_t at) {
    std::uint32_t v = 0;
    for (std::size_t k = 0; k < 4; ++k) v = (v << 8) | static_cast<unsigned char>(s[at + k]);
    return v;
}

double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? NAN : v[v.size() / 2];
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
                            "SELECT t.id, a.D_mm / g.d_mm, g.d_mm FROM trials t JOIN grains g ON "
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
            // And its radial profiles, bins of d/2: the paper's phi(x) with phi_ff = 0.56 and
            // l = 1.2 d at each bin's centroid, and the corrected free-fall velocity.
            const double dd = q.getColumn(2).getDouble() / 1000, D = x * dd;
            for (int m = 0; m <= static_cast<int>(std::floor(x)); ++m) {
                const double rc = m * dd / 2, r = analysis::bin_centroid(rc, dd, D);
                res.aperture.r_m.push_back(rc);
                res.aperture.phi_r.push_back(analysis::packing_profile(r, D, 0.56, 1.2 * dd));
                res.aperture.u_r_m_s.push_back(analysis::corrected_velocity(r, D, dd, -0.63));
            }
            res.aperture.covariance_error = 0.015 / x;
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
    // And a fifth of a decade of D (8 to 12 mm, the demo's apertures), with phi_ff given.
    REQUIRE(run({bin(), "report", "--db", db_path, "--out", dir + "/short", "--grain", "glass-2.10",
                 "--D-min", "8", "--D-max", "12", "--phi-ff", "0.55", "--no-trials"})
                .exit_code == 0);
    auto rep = run({bin(), "report", "--db", db_path, "--out", dir + "/all", "--no-trials"});
    INFO(rep.err);
    REQUIRE(rep.exit_code == 0);
    for (const char* f :
         {"fig2_flux_vs_D", "fig3a_uz_vs_ratio", "fig3c_phi_vs_ratio", "fig4_F_vs_ratio",
          "figS3_uc_uz_vs_ratio", "figS4_phi_vs_ratio", "figS7_F_vs_ratio",
          "fig3b_phi_vs_x_glass-1.15", "figS2_uz_vs_r_glass-1.15"}) {
        INFO(f);
        CHECK(fs::exists(dir + "/all/" + f + ".svg"));
        CHECK(fs::exists(dir + "/all/" + f + ".png"));
    }
    std::vector<std::string> figures;
    for (const char* sub : {"/one", "/all", "/short"})
        for (const auto& e : fs::directory_iterator(dir + sub))
            if (e.path().extension() == ".svg") figures.push_back(e.path().string());
    REQUIRE(figures.size() >= 14);
    for (const auto& svg : figures) {
        INFO(svg);
        const auto sp = read_svg(svg);
        const auto& texts = sp.texts;
        const std::pair<double, double> page{sp.W, sp.H};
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
        // At least three numbers an axis, so that a reader can tell its scale.
        CHECK(numbers_low >= 3);
        CHECK(numbers_left >= 3);
    }
    // Figures that drop into a paper, read from the files.
    constexpr double px_per_mm = 1004 / 85.0;  // the report draws 85 mm as 1004 pixels
    // No DEM group, no DEM figure: glass-2.10's report has neither Fig. 3a, 3b, S2, S3 nor S4.
    for (const char* f : {"fig3a_uz_vs_ratio", "figS3_uc_uz_vs_ratio", "figS4_phi_vs_ratio",
                          "fig3b_phi_vs_x_glass-2.10", "figS2_uz_vs_r_glass-2.10"})
        CHECK_FALSE(fs::exists(dir + "/one/" + std::string(f) + ".svg"));
    CHECK_FALSE(fs::exists(dir + "/one/dem_fields.md"));
    // The DEM's table: the profiles' fit gives back the phi_ff and l they were made with, and
    // beta the -0.63 of <u_z>_A (the records hold exact values: only the fits' plumbing is
    // tested here; test_campaign tests the fits on binned, noisy data).
    {
        const auto md = read_all(dir + "/all/dem_fields.md");
        INFO(md);
        CHECK(md.find("| phi_ff of the plug, from the profiles phi(x) | 0.560 ± 0 |") !=
              std::string::npos);
        CHECK(md.find("| l/d from the profiles phi(x) | 1.20 ± 0 |") != std::string::npos);
        CHECK(md.find("| beta of <u_z>_A/sqrt(gD) = 1 - (D/d)^beta | -0.630 ± 0 |") !=
              std::string::npos);
        CHECK(md.find("covariance error at the smallest D/d") != std::string::npos);
    }
    std::map<std::string, std::set<std::string>> grain_colours;  // grain -> its legend colours
    for (const auto& svg : figures) {
        INFO(svg);
        const auto sp = read_svg(svg);
        // 85 mm wide, as tall as its viewBox at that scale (0.01 mm: the attribute's digits).
        CHECK(sp.width == "85.00mm");
        REQUIRE(sp.height.size() > 2);
        CHECK(sp.height.substr(sp.height.size() - 2) == "mm");
        CHECK(std::stod(sp.height) == Approx(sp.H / px_per_mm).margin(0.01));
        // The PNG beside it: 300 dpi (11811 pixels a metre) in a pHYs chunk right after IHDR,
        // its CRC right.
        const auto png = read_all(svg.substr(0, svg.size() - 4) + ".png");
        REQUIRE(png.size() > 60);
        CHECK(png.compare(37, 4, "pHYs") == 0);
        CHECK(be32(png, 33) == 9);
        CHECK(be32(png, 41) == 11811);
        CHECK(be32(png, 45) == 11811);
        CHECK(png[49] == 1);
        CHECK(be32(png, 50) == crc32(0, reinterpret_cast<const Bytef*>(png.data() + 37), 13));
        // Unicode and sub- and superscripts, not ASCII spelling.
        for (const auto& t : sp.texts)
            for (const char* ascii : {"phi", "sqrt", "<u_z>", "Q_ff", "u_c"}) {
                INFO(t.text);
                CHECK(t.text.find(ascii) == std::string::npos);
            }
        // Every marker after every curve in the file: drawn over them. A trial's figure draws
        // its fit (red) over the window's markers, and the rest under them.
        const bool trial = svg.find("/trial-") != std::string::npos;
        std::size_t last_curve = 0, first_marker = std::string::npos, last_marker = 0,
                    first_fit = std::string::npos;
        std::vector<const SvgLine*> markers;
        for (const auto& l : sp.lines) {
            if (trial && l.width > 4 && l.stroke == "#D62728" &&
                l.centre().first > 12 * px_per_mm)  // (not the legend's sample)
                first_fit = std::min(first_fit, l.at);
            else if (l.width > 4)
                last_curve = std::max(last_curve, l.at);
            if (l.marker(px_per_mm)) {
                first_marker = std::min(first_marker, l.at);
                last_marker = std::max(last_marker, l.at);
                markers.push_back(&l);
            }
        }
        CHECK(first_marker > last_curve);
        if (trial) CHECK(first_fit > last_marker);
        // No marker under the inset: its frame is ringed by its labels, the smaller text.
        double big = 0;
        for (const auto& t : sp.texts) big = std::max(big, t.size);
        double ix0 = 1e300, ix1 = -1e300, iy0 = 1e300, iy1 = -1e300;
        for (const auto& t : sp.texts)
            if (t.size < 0.95 * big)
                for (auto [x, y] : {std::pair{t.x0, t.y0}, std::pair{t.x1, t.y1}})
                    ix0 = std::min(ix0, x), ix1 = std::max(ix1, x), iy0 = std::min(iy0, y),
                    iy1 = std::max(iy1, y);
        for (const auto* m : markers) {
            auto [x, y] = m->centre();
            CHECK_FALSE((x > ix0 && x < ix1 && y > iy0 && y < iy1));
        }
        // The legend: its rows' labels start 13 mm from the left edge; a row's marker is at
        // 7 mm, its line from 3 to 11 mm, on the label's row.
        std::map<std::string, std::string> row_colour;  // label -> colour
        for (const auto& t : sp.texts) {
            if (std::abs(t.x0 / px_per_mm - 13) > 0.3) continue;
            const double row_y = t.y0 - 0.35 * t.size;  // the text's middle
            for (const auto& l : sp.lines) {
                auto [x, y] = l.centre();
                if (x > 12 * px_per_mm || std::abs(y - row_y) > 0.5 * t.size) continue;
                if (l.marker(px_per_mm) || l.width > 4) row_colour[t.text] = l.stroke;
            }
        }
        for (const auto& [label, colour] : row_colour) {
            const auto grain = label.substr(0, label.find_first_of(" ,"));
            if (grain.rfind("glass-", 0) == 0) grain_colours[grain].insert(colour);
        }
        // Fig. S7: a colour a law (fitted and published alike), no two laws in one colour, and
        // no law in a grain's colour.
        if (svg.find("figS7") != std::string::npos) {
            std::map<std::string, std::set<std::string>> law;
            std::map<std::string, std::string> colour_law;
            for (const auto& [label, colour] : row_colour)
                if (label.find(", fitted") != std::string::npos ||
                    label.find(", published") != std::string::npos)
                    law[label.substr(0, label.find(','))].insert(colour);
            if (svg.find("/all/") != std::string::npos) CHECK(law.size() == 5);  // all fitted
            for (const auto& [name, colours] : law) {
                INFO(name);
                CHECK(colours.size() == 1);
                CHECK(colour_law.emplace(*colours.begin(), name).second);
            }
            for (const auto& [label, colour] : row_colour)
                if (label.rfind("glass-", 0) == 0) CHECK(colour_law.count(colour) == 0);
        }
        // A dashed line is visibly dashed: dashes of about 2.2 mm with gaps of 1.3 mm (the
        // pattern's design; 0.4 mm either way for a dash cut by a curve's samples).
        std::map<std::string, std::vector<const SvgLine*>> pieces;  // thick 2-point polylines
        for (const auto& l : sp.lines)
            if (l.width > 4 && l.pts.size() <= 3) pieces[l.stroke].push_back(&l);
        for (const auto& [colour, ls] : pieces) {
            if (ls.size() < 6) continue;  // a legend's solid sample, not a dashed line
            INFO(colour);
            // A dash that spans a curve's sample points is written as one polyline a sample:
            // pieces that meet are one dash.
            std::vector<double> dash, gap;
            double run = 0;
            for (std::size_t k = 0; k < ls.size(); ++k) {
                run += ls[k]->length() / px_per_mm;
                if (k + 1 == ls.size()) break;  // the last dash, cut by the curve's end
                auto [ax, ay] = ls[k]->pts.back();
                auto [bx, by] = ls[k + 1]->pts.front();
                const double g = std::hypot(bx - ax, by - ay) / px_per_mm;
                if (g < 0.05) continue;
                dash.push_back(run);
                run = 0;
                if (g < 5) gap.push_back(g);  // (not the jump to the legend's sample)
            }
            CHECK(median(dash) == Approx(2.2).margin(0.4));
            CHECK(median(gap) == Approx(1.3).margin(0.4));
        }
    }
    // A grain keeps its colour in every figure.
    CHECK(grain_colours.size() == 5);
    for (const auto& [grain, colours] : grain_colours) {
        INFO(grain);
        CHECK(colours.size() == 1);
    }
    // SILOFLUX_KEEP_REPORT=DIR keeps the figures for a look.
    if (const char* keep = std::getenv("SILOFLUX_KEEP_REPORT"))
        fs::copy(dir, keep, fs::copy_options::recursive);
    fs::remove_all(dir);
}
