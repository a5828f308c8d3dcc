// report: the campaign's figures and parameter tables.
#include <fmt/format.h>
#include <CLI/CLI.hpp>

#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>
#include <memory>

#include "apps/cli.hpp"
#include "db/analyses.hpp"
#include "pipeline/campaign_analysis.hpp"
#include "pipeline/filter_args.hpp"
#include "report/report.hpp"

namespace siloflux::app {

namespace {

struct ReportArgs {
    std::string db, out, compare;
    WindowArgs window;
    pipeline::FilterArgs filter;
    std::optional<double> phi_ff;
    double threshold = 50;
    bool no_trials = false, phi_ff_plain_mean = false, prefer_reparse = false;
    bool accept_curved = false;
};

// Two stored campaign analyses side by side (e.g. before and after a change of window).
int run_compare(const ReportArgs& a) {
    auto comma = a.compare.find(',');
    if (comma == std::string::npos)
        throw UsageError(
            fmt::format("--compare takes two analysis ids, like 3,7; not '{}'", a.compare));
    std::string ids[2] = {a.compare.substr(0, comma), a.compare.substr(comma + 1)};
    auto d = open_for_reading(a.db);
    nlohmann::json res[2];
    for (int k = 0; k < 2; ++k) {
        if (ids[k].empty() || ids[k].find_first_not_of("0123456789") != std::string::npos)
            throw UsageError(fmt::format("--compare: '{}' is not an analysis id", ids[k]));
        if (ids[k].size() > 18)
            throw UsageError(fmt::format("--compare: '{}' is not an analysis id", ids[k]));
        auto rec = db::load_analysis_record(d, std::stoll(ids[k]), db::AnalysisScope::campaign);
        if (!rec) throw UsageError(fmt::format("no campaign analysis {} in {}", ids[k], a.db));
        res[k] = nlohmann::json::parse(rec->results_json, nullptr, false);
        if (!res[k].is_object())
            throw UsageError(fmt::format("campaign analysis {} is damaged (not JSON)", ids[k]));
        // A campaign that failed has nothing to compare (older siloflux stored those too).
        if (!res[k].value("ok", false))
            throw UsageError(fmt::format("campaign analysis {} failed ({}): nothing to compare",
                                         ids[k], res[k].value("message", "no message")));
    }
    std::error_code ec;
    std::filesystem::create_directories(a.out, ec);
    if (ec) throw UsageError(fmt::format("cannot create {}: {}", a.out, ec.message()));
    auto num = [](const nlohmann::json& j, const char* f = "{:.5g}") {
        return j.is_number() ? fmt::format(fmt::runtime(f), j.get<double>()) : std::string("-");
    };
    std::string md = fmt::format("# Campaign analyses {} and {} side by side\n\n", ids[0], ids[1]);
    for (int k = 0; k < 2; ++k) {
        const auto& p = res[k]["params"];
        // Its window: one for all trials (given), each trial's own, or (older records) the pair.
        std::string window = p.contains("window") ? p["window"].dump()
                             : p.contains("window_kg")
                                 ? fmt::format("{} kg, time window {} s", p["window_kg"].dump(),
                                               p.value("time_window_s", nlohmann::json()).dump())
                                 : std::string("-");
        md += fmt::format("- analysis {}: window {}, phi_ff {} ({})\n", ids[k], window,
                          num(res[k]["phi_ff"]["value"], "{:.4f}"),
                          res[k]["phi_ff"].value("method", std::string("-")));
    }
    md += fmt::format(
        "\n| grain | D (mm) | D/d | Q ({}) kg/s | Q ({}) kg/s | change | F ({}) | F ({}) "
        "|\n|---|---|---|---|---|---|---|---|\n",
        ids[0], ids[1], ids[0], ids[1]);
    for (const auto& g : res[0]["groups"]) {
        const nlohmann::json* other = nullptr;
        for (const auto& h : res[1]["groups"])
            if (h["grain"] == g["grain"] && h["D_mm"] == g["D_mm"]) other = &h;
        std::string change = "-";
        if (other && (*other)["Q_mean_kg_s"].is_number() && g["Q_mean_kg_s"].is_number())
            change = fmt::format(
                "{:+.2f} %",
                100 * ((*other)["Q_mean_kg_s"].get<double>() / g["Q_mean_kg_s"].get<double>() - 1));
        md += fmt::format("| {} | {} | {:.1f} | {} | {} | {} | {} | {} |\n",
                          g["grain"].get<std::string>(), num(g["D_mm"]), g["ratio"].get<double>(),
                          num(g["Q_mean_kg_s"]), other ? num((*other)["Q_mean_kg_s"]) : "-", change,
                          num(g["F"], "{:.3f}"), other ? num((*other)["F"], "{:.3f}") : "-");
    }
    md += "\n| law | parameter | analysis " + ids[0] + " | analysis " + ids[1] +
          " |\n|---|---|---|---|\n";
    // A law that was not fitted (too few points, no convergence, a singular Jacobian) shows as
    // failed, with why, never with the numbers the fit stopped at.
    auto param = [&](const nlohmann::json& law, const std::string& p) {
        if (!law.value("ok", false)) return fmt::format("failed: {}", law.value("message", ""));
        return num(law["params"][p]["value"]);
    };
    for (std::size_t l = 0; l < res[0]["laws"].size() && l < res[1]["laws"].size(); ++l)
        for (const auto& [p, v] : res[0]["laws"][l]["params"].items())
            md +=
                fmt::format("| {} | {} | {} | {} |\n", res[0]["laws"][l]["law"].get<std::string>(),
                            p, param(res[0]["laws"][l], p), param(res[1]["laws"][l], p));
    auto path =
        (std::filesystem::path(a.out) / fmt::format("compare-{}-{}.md", ids[0], ids[1])).string();
    std::ofstream f(path);
    f << md;
    if (!f) throw std::runtime_error(fmt::format("cannot write {}", path));
    fmt::print("{}\n", path);
    return exit_ok;
}

int run_report(const ReportArgs& a) {
    if (a.out.empty()) throw UsageError("--out DIR is required");
    if (!a.compare.empty()) return run_compare(a);
    const auto w = a.window.window();
    analysis::CampaignConfig cc;
    cc.phi_ff_given = a.phi_ff;
    cc.phi_ff_plain_mean = a.phi_ff_plain_mean;
    cc.ratio_threshold = a.threshold;
    try {
        cc.validate();
    } catch (const std::invalid_argument& e) {
        throw UsageError(e.what());
    }
    auto f = a.filter.filter();
    auto d = open_for_reading(a.db);
    auto run = pipeline::analyse_campaign_from_db(d, f, {w, a.prefer_reparse, a.accept_curved}, cc);
    auto files = report::write_report(d, run, a.out, !a.no_trials);
    for (const auto& p : files.written) fmt::print("{}\n", p);
    if (!run.result.ok) {
        fmt::print(stderr, "campaign figures not written: {}\n",
                   pipeline::campaign_message(run.result, pipeline::ParamNames::cli));
        return exit_failure;
    }
    fmt::print(stderr, "wrote {} files to {} (phi_ff = {:.4f}, {})\n", files.written.size(), a.out,
               run.result.phi_ff.value, run.result.phi_ff.method);
    return exit_ok;
}

}  // namespace

void register_report_command(CLI::App& app, Action& action) {
    auto a = std::make_shared<ReportArgs>();
    auto* c =
        app.add_subcommand("report",
                           "write the campaign's figures (PNG and SVG: M(t) per trial, Q vs D, "
                           "<phi>_A vs D/d, F vs D/d with the laws) and its parameter tables");
    add_db_option(c, a->db);
    c->add_option("--out,-o", a->out, "folder to write into")->required();
    add_filter_options(c, a->filter, false);
    c->add_option("--phi-ff", a->phi_ff, "use this free-fall packing instead of estimating it");
    c->add_flag("--phi-ff-plain-mean", a->phi_ff_plain_mean,
                "phi_ff as the plain mean of <phi>_A above the threshold, not bias-corrected");
    c->add_option("--threshold", a->threshold, "phi_ff from the groups with D/d above this")
        ->capture_default_str();
    a->window.add(c);
    c->add_flag("--prefer-reparse", a->prefer_reparse,
                "of the copies of one discharge, take the newest reparse rather than the original");
    c->add_flag("--accept-curved", a->accept_curved,
                "take trials whose window is curved too (left out by default, as not steady)");
    c->add_flag("--no-trials", a->no_trials, "no per-trial M(t) figures");
    c->add_option("--compare", a->compare,
                  "two stored campaign analysis ids, A,B: a table of both side by side");
    c->callback([a, &action] { action = [a] { return run_report(*a); }; });
}

}  // namespace siloflux::app
