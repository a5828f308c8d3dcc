// trials, catalog, analyze.
#include <fmt/format.h>
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>

#include "apps/cli.hpp"
#include "daq/ohaus_protocol.hpp"
#include "db/catalog.hpp"
#include "db/merge.hpp"
#include "db/pictures.hpp"
#include "db/trials.hpp"
#include "pipeline/campaign_analysis.hpp"
#include "pipeline/filter_args.hpp"
#include "pipeline/trial_analysis.hpp"
#include "pipeline/trial_export.hpp"
#include "pipeline/trial_json.hpp"
#include "pipeline/trial_repeat.hpp"

namespace siloflux::app {

namespace {

std::string opt_text(const std::optional<double>& v, const char* f = "{:g}") {
    return v ? fmt::format(fmt::runtime(f), *v) : std::string("-");
}

// ---- trials ---------------------------------------------------------------------------------

struct TrialsListArgs {
    std::string db;
    pipeline::FilterArgs filter;
    bool json = false;
};

int run_trials_list(const TrialsListArgs& a) {
    auto f = a.filter.filter();
    auto d = open_for_reading(a.db);
    auto trials = db::list_trials(d, f);
    if (a.json) {
        nlohmann::json out = nlohmann::json::array();
        for (const auto& t : trials) out.push_back(pipeline::trial_json(t));
        fmt::print("{}\n", out.dump(2));
        return exit_ok;
    }
    fmt::print("{:>5}  {:<11}  {:<10}  {:<24}  {:<12}  {:>6}  {:>6}  {:>6}  {:>7}  {:>8}\n", "id",
               "status", "source", "created (UTC)", "grain", "d mm", "D mm", "D/d", "fill kg",
               "samples");
    for (const auto& t : trials)
        fmt::print("{:>5}  {:<11}  {:<10}  {:<24}  {:<12}  {:>6}  {:>6}  {:>6}  {:>7}  {:>8}{}\n",
                   t.id, db::to_string(t.status), db::to_string(t.source), t.created_utc,
                   t.grain.empty() ? "-" : t.grain, opt_text(t.d_mm), opt_text(t.D_mm),
                   opt_text(t.ratio, "{:.1f}"), opt_text(t.fill_kg), t.samples,
                   t.excluded ? "  (excluded)" : "");
    fmt::print("{} trial{}\n", trials.size(), trials.size() == 1 ? "" : "s");
    return exit_ok;
}

struct TrialsShowArgs {
    std::string db, id;
    bool json = false;
};

int run_trials_show(const TrialsShowArgs& a) {
    auto d = open_for_reading(a.db);
    auto t = db::find_trial(d, a.id);
    auto events = db::load_events(d, t.id);
    nlohmann::json j = pipeline::trial_detail_json(d, t);
    if (a.json) {
        fmt::print("{}\n", j.dump(2));
        return exit_ok;
    }
    fmt::print("trial {}  uid {}\n  status   {}{}\n  source   {}\n  created  {}\n", t.id, t.uid,
               db::to_string(t.status), t.reason.empty() ? "" : " (" + t.reason + ")",
               db::to_string(t.source), t.created_utc);
    fmt::print("  grain    {}  d = {} mm\n  aperture {}  D = {} mm  D/d = {}\n  fill     {} kg\n",
               t.grain.empty() ? "-" : t.grain, opt_text(t.d_mm),
               t.aperture.empty() ? "-" : t.aperture, opt_text(t.D_mm), opt_text(t.ratio, "{:.2f}"),
               opt_text(t.fill_kg));
    fmt::print("  silo     {}\n  operator {}\n  notes    {}\n", t.silo.empty() ? "-" : t.silo,
               t.operator_name.empty() ? "-" : t.operator_name, t.notes.empty() ? "-" : t.notes);
    if (t.excluded) fmt::print("  excluded {}\n", t.exclusion_reason);
    if (t.parent_trial_id) fmt::print("  parent   trial {}\n", *t.parent_trial_id);
    if (t.copy_kind)
        fmt::print("  copy     {} of {}{}\n", db::to_string(*t.copy_kind), t.copy_of_uid,
                   t.time_scale && *t.time_scale != 1.0
                       ? fmt::format(", its clock {:g} times the original's (time-compressed)",
                                     *t.time_scale)
                       : "");
    fmt::print("  samples  {}   bad lines {}\n  command  {}\n", t.samples, t.bad_lines,
               j.value("command", ""));
    if (j.contains("settings") && j["settings"].is_object())
        fmt::print("  settings {}\n", j["settings"].dump());
    for (const auto& e : events)
        fmt::print("  event    {:>8}  {}  {}\n", e.t_s ? fmt::format("{:.2f} s", *e.t_s) : "-",
                   e.kind, e.note);
    for (const auto& p : j["pictures"])
        fmt::print("  picture  {} ({} x {} px): {}\n", p["name"].get<std::string>(),
                   p["width_px"].get<int>(), p["height_px"].get<int>(),
                   p["caption"].get<std::string>());
    if (!j["pictures"].empty())
        fmt::print("  pictures {} KB in the database\n",
                   (db::trial_pictures_bytes(d, t.id) + 512) / 1024);
    return exit_ok;
}

// ---- export, delete, exclude, coverage, repeat ---------------------------------------------

struct ExportArgs {
    std::string db, id, format = "csv", out;
    bool all = false;
};

int run_export(const ExportArgs& a) {
    if (a.format != "csv" && a.format != "json")
        throw UsageError(fmt::format("--format must be csv or json, not '{}'", a.format));
    if (a.all == !a.id.empty()) throw UsageError("give a trial id, or --all");
    auto d = open_for_reading(a.db);
    std::vector<db::TrialSummary> trials;
    if (a.all)
        trials = db::list_trials(d);
    else
        trials.push_back(db::find_trial(d, a.id));
    const std::string text = pipeline::export_trials(
        d, trials, a.format == "csv" ? pipeline::ExportFormat::csv : pipeline::ExportFormat::json,
        a.all);
    if (a.out.empty() || a.out == "-") {
        fmt::print("{}", text);
        return exit_ok;
    }
    pipeline::write_file_atomically(a.out, text);
    fmt::print(stderr, "wrote {} trial{} to {}\n", trials.size(), trials.size() == 1 ? "" : "s",
               a.out);
    return exit_ok;
}

int run_delete(const std::string& path, const std::string& id, bool yes) {
    db::Database d(path, db::OpenMode::existing);
    auto t = db::find_trial(d, id);
    if (!yes) {
        if (!::isatty(STDIN_FILENO))
            throw UsageError("not deleting without --yes when not asked on a terminal");
        fmt::print(stderr, "delete trial {} ({}, {} samples, {})? [y/N] ", t.id, t.uid, t.samples,
                   db::to_string(t.status));
        std::string answer;
        std::getline(std::cin, answer);
        if (answer != "y" && answer != "Y" && answer != "yes") {
            fmt::print(stderr, "kept trial {}\n", t.id);
            return exit_failure;
        }
    }

    db::delete_trial(d, t.id);
    fmt::print("deleted trial {} ({})\n", t.id, t.uid);
    return exit_ok;
}

int run_exclude(const std::string& path, const std::string& id, const std::string& reason,
                bool include) {
    db::Database d(path, db::OpenMode::existing);

    auto t = db::find_trial(d, id);
    if (include) {
        db::include_trial(d, t.id);
        fmt::print("trial {} is included in campaigns again\n", t.id);
    } else {
        db::exclude_trial(d, t.id, reason);
        fmt::print("trial {} is excluded from campaigns: {}\n", t.id, reason);
    }
    return exit_ok;
}

struct CoverageArgs {
    std::string db;
    int repeats = 3;
    bool json = false, missing_only = false, prefer_reparse = false, accept_curved = false;
    WindowArgs window;
};

// Counts the trials the campaign would take: each discharge once, with a flux it uses.
int run_coverage(const CoverageArgs& a) {
    auto d = open_for_reading(a.db);
    auto cov = pipeline::campaign_coverage(
        d, {a.window.window(), a.prefer_reparse, a.accept_curved}, a.repeats);
    const auto& rows = cov.rows;
    if (a.json) {
        nlohmann::json out = nlohmann::json::array();
        for (const auto& r : rows)
            if (!a.missing_only || r.missing > 0)
                out.push_back({{"grain", r.grain},
                               {"d_mm", r.d_mm},
                               {"aperture", r.aperture},
                               {"D_mm", r.D_mm},
                               {"ratio", r.D_mm / r.d_mm},
                               {"repeats", r.repeats},
                               {"good", r.good},
                               {"missing", r.missing},
                               {"planned", r.planned}});
        fmt::print("{}\n", nlohmann::json{{"pairs", out}, {"left_out", cov.left_out}}.dump(2));
        return exit_ok;
    }
    fmt::print("{:<12}  {:<12}  {:>6}  {:>6}  {:>6}  {:>7}  {}\n", "grain", "aperture", "D/d",
               "good", "needed", "missing", "");
    int missing = 0;
    for (const auto& r : rows) {
        missing += r.missing;
        if (a.missing_only && r.missing == 0) continue;
        fmt::print("{:<12}  {:<12}  {:>6.1f}  {:>6}  {:>6}  {:>7}  {}\n", r.grain, r.aperture,
                   r.D_mm / r.d_mm, r.good, r.repeats, r.missing,
                   r.planned ? "" : "(not in the plan)");
    }
    fmt::print("{} pairs, {} trials still needed\n", rows.size(), missing);
    if (!cov.left_out.empty()) {
        fmt::print("not counted:");
        for (const auto& [why, n] : cov.left_out) fmt::print(" {} {};", n, why);
        fmt::print("\n");
    }
    return exit_ok;
}

struct PlanArgs {
    std::string db, grain;
    std::vector<std::string> apertures;
    int repeats = 3;
};

int run_plan_add(const PlanArgs& a) {
    db::Database d(a.db, db::OpenMode::existing);
    auto g = db::find_grain(d, a.grain);
    std::vector<db::Aperture> aps;
    for (const auto& key : a.apertures)
        aps.push_back(db::find_aperture(d, key));  // all checked first
    std::vector<std::int64_t> ids;
    for (const auto& ap : aps) ids.push_back(ap.id);
    db::set_plan(d, g.id, ids, a.repeats);  // all or none
    fmt::print("plan: {} x {} aperture{}, {} good trials each\n", g.name, aps.size(),
               aps.size() == 1 ? "" : "s", a.repeats);
    return exit_ok;
}

int run_repeat(const std::string& path, const std::string& id, bool run_it) {
    db::Database d(path, db::OpenMode::existing);
    auto cmd = pipeline::repeat_command(d, path, id);
    auto& argv = cmd.argv;
    const bool has_port = !cmd.needs_port;
    std::string line;
    for (const auto& a : argv) line += (line.empty() ? "" : " ") + shell_quote(a);
    if (!has_port) {
        if (run_it)
            throw UsageError(fmt::format(
                "trial {} was not recorded from a port (source {}): run the printed command with "
                "the balance's port in place of PORT",
                cmd.trial_id, cmd.source));
        fmt::print(stderr,
                   "trial {} was not recorded from a port (source {}): give the port for PORT\n",
                   cmd.trial_id, cmd.source);
    }
    if (!run_it) {
        fmt::print("{}\n", line);
        return exit_ok;
    }
    std::vector<char*> args;
    for (auto& a : argv) args.push_back(a.data());
    args.push_back(nullptr);
    ::execv("/proc/self/exe", args.data());
    throw std::runtime_error(fmt::format("cannot run {}: {}", line, std::strerror(errno)));
}

// ---- catalog --------------------------------------------------------------------------------

int run_catalog_load_paper(const std::string& path) {
    db::Database d(path, db::OpenMode::create);
    int n = db::load_paper_catalog(d);
    fmt::print("added {} catalog entries from the paper's Tables S1 and S2 and its silos to {}\n",
               n, path);
    return exit_ok;
}

int run_catalog_list(const std::string& path, const std::string& what, bool json) {
    if (what != "grains" && what != "apertures" && what != "silos" && what != "all")
        throw UsageError(
            fmt::format("catalog list takes grains, apertures, silos or all, not '{}'", what));
    auto d = open_for_reading(path);
    nlohmann::json out;
    if (what == "grains" || what == "all") {
        out["grains"] = nlohmann::json::array();
        for (const auto& g : db::list_grains(d))
            out["grains"].push_back({{"name", g.name},
                                     {"material", g.material},
                                     {"d_mm", g.d_mm},
                                     {"d_std_mm", pipeline::opt_json(g.d_std_mm)},
                                     {"rho_kg_m3", pipeline::opt_json(g.rho_kg_m3)},
                                     {"phi_cyl", pipeline::opt_json(g.phi_cyl)}});
    }
    if (what == "apertures" || what == "all") {
        out["apertures"] = nlohmann::json::array();
        for (const auto& a : db::list_apertures(d))
            out["apertures"].push_back({{"name", a.name},
                                        {"material", a.material},
                                        {"D_mm", a.D_mm},
                                        {"thickness_mm", pipeline::opt_json(a.thickness_mm)}});
    }
    if (what == "silos" || what == "all") {
        out["silos"] = nlohmann::json::array();
        for (const auto& s : db::list_silos(d))
            out["silos"].push_back(
                {{"name", s.name}, {"material", s.material}, {"diameter_mm", s.diameter_mm}});
    }
    if (json) {
        fmt::print("{}\n", out.dump(2));
        return exit_ok;
    }
    for (auto& [kind, items] : out.items()) {
        fmt::print("{}:\n", kind);
        for (auto& i : items) {
            std::string line = "  ";
            for (auto& [k, v] : i.items())
                line += fmt::format("{}={}  ", k, v.is_string() ? v.get<std::string>() : v.dump());
            fmt::print("{}\n", line);
        }
    }
    return exit_ok;
}

int run_catalog_show(const std::string& path, const std::string& name) {
    auto d = open_for_reading(path);
    nlohmann::json j;
    for (const auto& g : db::list_grains(d))
        if (g.name == name)
            j = {{"kind", "grain"},
                 {"name", g.name},
                 {"material", g.material},
                 {"d_mm", g.d_mm},
                 {"d_std_mm", pipeline::opt_json(g.d_std_mm)},
                 {"rho_kg_m3", pipeline::opt_json(g.rho_kg_m3)},
                 {"phi_cyl", pipeline::opt_json(g.phi_cyl)}};
    for (const auto& a : db::list_apertures(d))
        if (a.name == name)
            j = {{"kind", "aperture"},
                 {"name", a.name},
                 {"material", a.material},
                 {"D_mm", a.D_mm},
                 {"thickness_mm", pipeline::opt_json(a.thickness_mm)}};
    for (const auto& s : db::list_silos(d))
        if (s.name == name)
            j = {{"kind", "silo"},
                 {"name", s.name},
                 {"material", s.material},
                 {"diameter_mm", s.diameter_mm}};
    if (j.is_null())
        throw UsageError(fmt::format("no grain, aperture or silo named '{}' in {}", name, path));
    db::TrialFilter f;
    if (j["kind"] == "grain") f.grain = name;
    std::size_t trials = 0;
    for (const auto& t : db::list_trials(d, f))
        trials += (j["kind"] == "grain") || (j["kind"] == "aperture" && t.aperture == name) ? 1 : 0;
    if (j["kind"] != "silo") j["trials"] = trials;
    fmt::print("{}\n", j.dump(2));
    return exit_ok;
}

struct CatalogAddArgs {
    std::string db, name, material;
    double d_mm = 0, D_mm = 0, diameter_mm = 0;
    std::optional<double> d_std_mm, rho_kg_m3, phi_cyl, thickness_mm;
};

int run_catalog_add(const std::string& kind, const CatalogAddArgs& a) {
    db::Database d(a.db, db::OpenMode::create);
    std::int64_t id = 0;
    if (kind == "grain")
        id = db::add_grain(d, {0, a.name, a.material, a.d_mm, a.d_std_mm, a.rho_kg_m3, a.phi_cyl});
    else if (kind == "aperture")
        id = db::add_aperture(d, {0, a.name, a.material, a.D_mm, a.thickness_mm});
    else
        id = db::add_silo(d, {0, a.name, a.material, a.diameter_mm});
    fmt::print("added {} '{}' (id {}) to {}\n", kind, a.name, id, a.db);
    return exit_ok;
}

// ---- analyze --------------------------------------------------------------------------------

struct AnalyzeArgs {
    std::string db, trial;
    WindowArgs window;
    bool json = false, no_store = false, campaign = false, prefer_reparse = false;
    bool host_times = false, accept_curved = false;
    pipeline::FilterArgs filter;
    std::optional<double> phi_ff;
    bool phi_ff_plain_mean = false;
    double threshold = 50;
    bool threshold_given = false;
};

void print_campaign(const pipeline::CampaignRun& run) {
    const auto& r = run.result;
    if (!r.ok) {
        fmt::print("campaign: {}\n", pipeline::campaign_message(r, pipeline::ParamNames::cli));
        return;
    }
    fmt::print("{:<12} {:>7} {:>7} {:>7} {:>3} {:>11} {:>10} {:>10} {:>7} {:>7} {:>7}\n", "grain",
               "d mm", "D mm", "D/d", "n", "Q kg/s", "± se", "Q_ff", "F", "± se", "<phi>_A");
    bool few = false;
    for (const auto& g : r.groups) {
        few = few || g.few_trials;
        fmt::print(
            "{:<12} {:>7.3g} {:>7.3g} {:>7.1f} {:>3} {:>11.5g} {:>10.2g} {:>10.4g} {:>7.3f} "
            "{:>7.3f} {:>7.3f}{}\n",
            g.grain, g.d_m * 1000, g.D_m * 1000, g.ratio(), g.n, g.Q_mean, g.Q_se, g.Q_ff, g.F,
            g.F_se, g.phi_A, g.few_trials ? "  (few)" : "");
    }
    fmt::print(
        "(± se: the larger of the trials' spread, sd/sqrt(n), and their own errors, "
        "sqrt(sum se^2)/n{})\n",
        few ? fmt::format("; (few): fewer than {} trials, the paper's minimum",
                          analysis::min_trials_per_group)
            : "");
    for (const auto& g : r.groups)
        for (const auto& why : g.implausible)
            fmt::print("implausible: {} at D = {:g} mm: {}\n", g.grain, g.D_m * 1000, why);
    const auto& pf = r.phi_ff;
    fmt::print("\nphi_ff = {:.4f} ± {:.4f}  ({})\n", pf.value, pf.se, pf.method);
    if (pf.large_D)
        fmt::print(
            "  from {} group(s) with D/d > {:g}: plain mean {:.4f}, RMSE {:.4f}; biased low by "
            "about {:.4f} under F = 1 - exp(-D/{:.3g}d), corrected {:.4f}; velocity-corrected "
            "mean {:.4f}\n",
            pf.large_D->groups, run.config.ratio_threshold, pf.large_D->value, pf.large_D->rmse,
            pf.large_D->bias, pf.large_D->bias_n, pf.large_D->corrected,
            pf.large_D->velocity_corrected);
    if (pf.joint)
        fmt::print("  joint fit of phi_ff and n: {}\n",
                   pf.joint->ok
                       ? fmt::format("phi_ff = {:.4f} ± {:.4f}, n = {:.3g} ± {:.2g}, RMSE {:.4f}",
                                     pf.joint->phi_ff, pf.joint->phi_ff_se, pf.joint->n,
                                     pf.joint->n_se, pf.joint->rmse)
                       : std::string("did not converge"));
    fmt::print("\nlaws fitted to F(D/d):\n");
    for (const auto& f : r.fits) {
        const auto& info = analysis::law_info(f.law);
        std::string ps;
        for (std::size_t i = 0; i < info.params.size() && i < f.params.size(); ++i)
            ps += fmt::format("{}{} = {:.4g} ± {:.2g}", i ? ", " : "", info.params[i], f.params[i],
                              i < f.se.size() ? f.se[i] : NAN);
        std::string pub;
        for (const auto& p : r.published)
            if (p.law == f.law)
                pub = fmt::format("; published parameters give RMSE {:.4f}", p.rmse);
        fmt::print("  {:<14} {}{}\n", f.name,
                   f.ok ? fmt::format("{}, RMSE {:.4f}", ps, f.rmse) : "not fitted: " + f.message,
                   pub);
    }
    fmt::print(
        "\nsaturation against Q_ff: Beverloo 4 C phi_b / (pi phi_ff) = {:.3f}, Benyamine C' phi_b "
        "/ phi_ff "
        "= {:.3f} (phi_b = {:.3f})\n",
        r.beverloo_saturation, r.benyamine_saturation, r.phi_b);
    if (!run.left_out.empty()) {
        fmt::print("left out:");
        for (const auto& [why, n] : run.left_out) fmt::print(" {} {};", n, why);
        fmt::print("\n");
    }
    if (run.taken_ended > 0)
        fmt::print(
            "taken: {} trial{} whose flow ended with no fill known, the window closed "
            "before the end\n",
            run.taken_ended, run.taken_ended == 1 ? "" : "s");
    if (run.taken_flagged > 0)
        fmt::print(
            "flagged: {} trial{} taken whose interval rests on few degrees of freedom or "
            "a correlation at its limit (see analyze --trial)\n",
            run.taken_flagged, run.taken_flagged == 1 ? "" : "s");
}

int run_analyze(const AnalyzeArgs& a) {
    const auto cfg = a.window.window();
    if (a.campaign && !a.trial.empty()) throw UsageError("give --trial ID or --campaign, not both");
    if (!a.campaign && a.trial.empty()) throw UsageError("give --trial ID or --campaign");
    if (!a.campaign) {  // what only a campaign uses is refused, not ignored
        const char* campaign_only = a.phi_ff              ? "--phi-ff"
                                    : a.phi_ff_plain_mean ? "--phi-ff-plain-mean"
                                    : a.threshold_given   ? "--threshold"
                                                          : nullptr;
        if (campaign_only)
            throw UsageError(fmt::format(
                "{} is for a campaign's phi_ff: give --campaign (one trial has no phi_ff)",
                campaign_only));
        if (const auto f = a.filter.json(); !f.empty())
            throw UsageError(fmt::format(
                "the filters ({}) choose a campaign's trials: give --campaign, or --trial alone",
                f.dump()));
    }
    if (!a.campaign && a.prefer_reparse)
        throw UsageError("--prefer-reparse chooses among a campaign's copies: give --campaign");
    if (!a.campaign && a.accept_curved)
        throw UsageError("--accept-curved says which trials a campaign takes: give --campaign");
    if (a.campaign && a.host_times)
        throw UsageError(
            "--host-times is for one trial's analysis (--trial): a campaign fits each "
            "continuous stream on the balance's clock");
    if (a.campaign) {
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
        // --no-store only reads: a read-only database will do.
        auto d = a.no_store ? open_for_reading(a.db) : db::Database(a.db, db::OpenMode::existing);
        auto run =
            pipeline::analyse_campaign_from_db(d, f, {cfg, a.prefer_reparse, a.accept_curved}, cc);
        auto j = run.json();
        if (!a.no_store && run.result.ok) {  // a campaign that failed stores nothing
            j["analysis_id"] = pipeline::store_campaign(d, run, a.filter.json());
        }
        if (a.json)
            fmt::print("{}\n", j.dump(2));
        else
            print_campaign(run);
        return run.result.ok ? exit_ok : exit_failure;
    }
    auto d = a.no_store ? open_for_reading(a.db) : db::Database(a.db, db::OpenMode::existing);
    auto r = pipeline::analyse_trial(
        d, a.trial, cfg,
        a.host_times ? pipeline::TimeBasis::host : pipeline::TimeBasis::balance_clock);
    auto j = r.json();
    // No Q where the flow never started: said as "no window" is, with its class, and not stored.
    const bool no_flow = r.flux.ok && r.flux.classification == analysis::FlowClass::no_flow;
    const bool has_q = r.flux.ok && !no_flow;
    if (!a.no_store && has_q) j["analysis_id"] = pipeline::store_analysis(d, r);
    if (a.json) {
        fmt::print("{}\n", j.dump(2));
    } else if (no_flow) {
        fmt::print("trial {}: no flow (class no_flow): {}; no Q\n", r.trial.id, r.flux.message);
    } else if (!r.flux.ok) {
        fmt::print("trial {}: no flux: {}\n", r.trial.id, r.flux.message);
    } else {
        const auto& f = r.flux;
        fmt::print(
            "trial {}  {}  Q = {} kg/s  (95 %: ± {}, {:.3g} degrees of freedom; {}; R² = "
            "{:.6f}; n = {})\n",
            r.trial.id, analysis::to_string(f.classification),
            value_with_error(f.Q_kg_s, f.Q_se_kg_s), two_digits(f.Q_ci95_kg_s), f.dof, f.se_method,
            f.r2, f.n);
        fmt::print(
            "  window: {} rule, t = {:.2f}..{:.2f} s, M - M_open = {:.3f}..{:.3f} kg; opening at "
            "{:.2f} s ({})\n",
            analysis::to_string(f.rule), f.t0_s, f.t1_s, f.m0_kg, f.m1_kg, f.t_open_s,
            f.opening_marked ? "operator's mark" : "detected");
        for (const auto& c : f.clogs)
            fmt::print("  clog at {:.2f} s for {:.2f} s\n", c.t_s, c.duration_s);
        if (f.stops_in_window > 0)
            fmt::print(
                "  Q above is the flux of the flowing parts, the {} stop{} in the window left "
                "out; over the window with the stops: {} kg/s\n",
                f.stops_in_window, f.stops_in_window == 1 ? "" : "s",
                fmt::format("{:.4g}", f.Q_with_stops_kg_s));
        fmt::print("  times: {}\n", r.clock.note);
        if (!f.message.empty()) fmt::print("  note: {}\n", f.message);
    }
    return has_q ? exit_ok : exit_failure;
}

}  // namespace

// ---- sync -----------------------------------------------------------------------------------

struct SyncArgs {
    std::vector<std::string> from;
    std::string into;
    bool json = false;
};

int run_sync(const SyncArgs& a) {
    db::Database into(a.into, db::OpenMode::create, db::Durability::normal);
    nlohmann::json out = nlohmann::json::array();
    int refused = 0;
    for (const auto& f : a.from) {
        const auto merged = db::merge_trials(into, f);
        std::map<db::MergedTrial::State, int> n;
        for (const auto& m : merged) {
            ++n[m.state];
            refused += m.state == db::MergedTrial::State::refused;
            if (a.json) {
                out.push_back({{"from", f},
                               {"uid", m.uid},
                               {"from_id", m.from_id},
                               {"into_id", m.into_id ? nlohmann::json(*m.into_id) : nullptr},
                               {"state", db::to_string(m.state)},
                               {"records_added", m.records_added},
                               {"message", m.message}});
                continue;
            }
            if (m.state == db::MergedTrial::State::refused ||
                m.state == db::MergedTrial::State::skipped)
                fmt::print("{}: trial {} ({}) {}: {}\n", f, m.from_id, m.uid,
                           db::to_string(m.state), m.message);
        }
        if (!a.json) {
            auto count = [](int k) { return fmt::format("{} trial{}", k, k == 1 ? "" : "s"); };
            using S = db::MergedTrial::State;
            fmt::print(
                "{} -> {}: {} inserted, {} already there ({} of them with new records), {} "
                "skipped, {} refused\n",
                f, a.into, count(n[S::inserted]), n[S::identical] + n[S::updated], n[S::updated],
                n[S::skipped], n[S::refused]);
        }
    }
    if (a.json) fmt::print("{}\n", out.dump(2));
    return refused ? exit_failure : exit_ok;
}

void register_database_commands(CLI::App& app, Action& action) {
    auto ya = std::make_shared<SyncArgs>();
    auto* sync = app.add_subcommand(
        "sync",
        "merge the trials of other siloflux databases (a rig's own, a Slurm array's tasks') into "
        "one, by uid: each trial the same trial, its records added; run again, it adds nothing");
    sync->add_option("from", ya->from, "the databases to merge from (read, never written)")
        ->required()
        ->check(CLI::ExistingFile);
    sync->add_option("--into", ya->into, "the database to merge into (made if missing)")
        ->required();
    sync->add_flag("--json", ya->json, "print each trial's outcome as JSON");
    sync->callback([ya, &action] { action = [ya] { return run_sync(*ya); }; });

    auto* trials = app.add_subcommand("trials", "list, show and manage recorded trials");
    trials->require_subcommand(1);

    auto la = std::make_shared<TrialsListArgs>();
    auto* list = trials->add_subcommand("list", "list trials, with filters");
    add_db_option(list, la->db);
    add_filter_options(list, la->filter);
    list->add_flag("--json", la->json, "print a JSON array");
    list->callback([la, &action] { action = [la] { return run_trials_list(*la); }; });

    auto sa = std::make_shared<TrialsShowArgs>();
    auto* show = trials->add_subcommand("show", "one trial's metadata, settings and events");
    add_db_option(show, sa->db);
    show->add_option("id", sa->id, "trial id or uid")->required();
    show->add_flag("--json", sa->json, "print JSON");
    show->callback([sa, &action] { action = [sa] { return run_trials_show(*sa); }; });

    auto ea = std::make_shared<ExportArgs>();
    auto* ex = trials->add_subcommand(
        "export",
        "write trials' samples as CSV (one header row, units in the column names) or JSON");
    add_db_option(ex, ea->db);
    ex->add_option("id", ea->id, "trial id or uid");
    ex->add_flag("--all", ea->all, "every trial");
    ex->add_option("--format", ea->format, "csv or json")->capture_default_str();
    ex->add_option("--out,-o", ea->out, "file to write (default: standard output)");
    ex->callback([ea, &action] { action = [ea] { return run_export(*ea); }; });

    struct IdArgs {
        std::string db, id, reason;
        bool yes = false, run = false;
    };
    auto da = std::make_shared<IdArgs>();
    auto* del = trials->add_subcommand("delete", "delete a trial and all its data (asks first)");
    add_db_option(del, da->db);
    del->add_option("id", da->id, "trial id or uid")->required();
    del->add_flag("--yes,-y", da->yes, "do not ask");
    del->callback([da, &action] { action = [da] { return run_delete(da->db, da->id, da->yes); }; });

    auto xa = std::make_shared<IdArgs>();
    auto* exc = trials->add_subcommand("exclude", "leave a trial out of campaigns (it is kept)");
    add_db_option(exc, xa->db);
    exc->add_option("id", xa->id, "trial id or uid")->required();
    exc->add_option("--reason", xa->reason, "why")->required();
    exc->callback([xa, &action] {
        action = [xa] { return run_exclude(xa->db, xa->id, xa->reason, false); };
    });

    auto ia = std::make_shared<IdArgs>();
    auto* inc = trials->add_subcommand("include", "take an excluded trial back into campaigns");
    add_db_option(inc, ia->db);
    inc->add_option("id", ia->id, "trial id or uid")->required();
    inc->callback(
        [ia, &action] { action = [ia] { return run_exclude(ia->db, ia->id, "", true); }; });

    auto cva = std::make_shared<CoverageArgs>();
    auto* cov = trials->add_subcommand(
        "coverage", "good trials per grain x aperture pair of the plan, and what is missing");
    add_db_option(cov, cva->db);
    cov->add_option("--repeats", cva->repeats, "good trials needed for pairs not in the plan")
        ->capture_default_str();
    cov->add_flag("--missing", cva->missing_only, "only the pairs that still need trials");
    cov->add_flag("--json", cva->json, "print JSON");
    cov->add_flag("--prefer-reparse", cva->prefer_reparse,
                  "count the newest reparse of a discharge rather than the original (as analyze "
                  "--campaign --prefer-reparse)");
    cov->add_flag(
        "--accept-curved", cva->accept_curved,
        "count trials whose window is curved too (as analyze --campaign --accept-curved)");
    cva->window.add(cov);
    cov->callback([cva, &action] { action = [cva] { return run_coverage(*cva); }; });

    auto pla = std::make_shared<PlanArgs>();
    auto* plan = trials->add_subcommand("plan", "add grain x aperture pairs to the lab's plan");
    add_db_option(plan, pla->db);
    plan->add_option("--grain", pla->grain, "grain batch")->required();
    plan->add_option("--aperture", pla->apertures, "apertures (names or D in mm)")->required();
    plan->add_option("--repeats", pla->repeats, "good trials needed per pair")
        ->capture_default_str();
    plan->callback([pla, &action] { action = [pla] { return run_plan_add(*pla); }; });

    auto ra = std::make_shared<IdArgs>();
    auto* rep = trials->add_subcommand(
        "repeat",
        "print the command that records a trial like this one again: the acquire with its "
        "metadata, or for a simulation the simulate with its scenario (--run runs it)");
    add_db_option(rep, ra->db);
    rep->add_option("id", ra->id, "trial id or uid")->required();
    rep->add_flag("--run", ra->run, "run the command");
    rep->callback([ra, &action] { action = [ra] { return run_repeat(ra->db, ra->id, ra->run); }; });

    auto* catalog = app.add_subcommand("catalog", "grain batches, apertures and silos");
    catalog->require_subcommand(1);
    auto cdb = std::make_shared<std::string>();
    auto* lp = catalog->add_subcommand(
        "load-paper", "load the paper's grains (Table S1), apertures (Table S2) and silos");
    add_db_option(lp, *cdb);
    lp->callback([cdb, &action] { action = [cdb] { return run_catalog_load_paper(*cdb); }; });
    auto ldb = std::make_shared<std::string>();
    auto what = std::make_shared<std::string>("all");
    auto ljson = std::make_shared<bool>(false);
    auto* cl = catalog->add_subcommand("list", "list the catalog");
    add_db_option(cl, *ldb);
    cl->add_option("what", *what, "grains, apertures, silos or all")->capture_default_str();
    cl->add_flag("--json", *ljson, "print JSON");
    cl->callback([=, &action] { action = [=] { return run_catalog_list(*ldb, *what, *ljson); }; });

    auto sdb = std::make_shared<std::string>();
    auto sname = std::make_shared<std::string>();
    auto* cs = catalog->add_subcommand("show", "one catalog entry (and how many trials use it)");
    add_db_option(cs, *sdb);
    cs->add_option("name", *sname, "grain, aperture or silo name")->required();
    cs->callback([=, &action] { action = [=] { return run_catalog_show(*sdb, *sname); }; });

    for (std::string kind : {"grain", "aperture", "silo"}) {
        auto ca = std::make_shared<CatalogAddArgs>();
        auto* add = catalog->add_subcommand(kind, "add a " + kind + " to the catalog");
        add_db_option(add, ca->db);
        add->add_option("name", ca->name, "a unique name")->required();
        add->add_option("--material", ca->material, "material");
        if (kind == "grain") {
            add->add_option("--d", ca->d_mm, "mean grain diameter, mm")->required();
            add->add_option("--d-std", ca->d_std_mm, "standard deviation of the diameter, mm");
            add->add_option("--rho", ca->rho_kg_m3, "grain density rho_g, kg/m3");
            add->add_option("--phi-cyl", ca->phi_cyl, "packing fraction in the silo at rest");
        } else if (kind == "aperture") {
            add->add_option("--D", ca->D_mm, "aperture diameter, mm")->required();
            add->add_option("--thickness", ca->thickness_mm, "plate thickness, mm");
        } else {
            add->add_option("--diameter", ca->diameter_mm, "inner diameter, mm")->required();
        }
        add->callback(
            [ca, kind, &action] { action = [ca, kind] { return run_catalog_add(kind, *ca); }; });
    }

    auto aa = std::make_shared<AnalyzeArgs>();
    auto* an =
        app.add_subcommand("analyze", "fit the steady flux Q of a trial and store the result");
    add_db_option(an, aa->db);
    an->add_option("--trial", aa->trial, "trial id or uid");
    an->add_flag("--campaign", aa->campaign,
                 "analyse a campaign: the trials of the filters, grouped by grain and aperture");
    add_filter_options(an, aa->filter, false);
    an->add_option("--phi-ff", aa->phi_ff,
                   "campaign: use this free-fall packing (e.g. 0.56) instead of estimating it");
    an->add_flag("--phi-ff-plain-mean", aa->phi_ff_plain_mean,
                 "campaign: phi_ff as the plain mean of <phi>_A over D/d above the threshold (the "
                 "paper's way), not corrected for its bias under F = 1 - exp(-D/nd)");
    an->add_option("--threshold", aa->threshold,
                   "campaign: phi_ff from the groups with D/d above this")
        ->capture_default_str();
    aa->window.add(an);
    an->add_flag("--prefer-reparse", aa->prefer_reparse,
                 "campaign: of the copies of one discharge, take the newest reparse of its capture "
                 "rather than the original recording");
    an->add_flag("--accept-curved", aa->accept_curved,
                 "campaign: take trials whose window is curved (the slope changes by more than "
                 "10 % across it) too; by default they are left out, as not steady");
    an->add_flag("--host-times", aa->host_times,
                 "fit against the host's time stamps of each line, not the balance's own clock "
                 "(which a continuous stream is fitted against by default)");
    an->add_flag("--no-store", aa->no_store, "do not store an analysis record");
    an->add_flag("--json", aa->json, "print JSON");
    an->callback([aa, an, &action] {
        aa->threshold_given = an->count("--threshold") > 0;
        action = [aa] { return run_analyze(*aa); };
    });
}

}  // namespace siloflux::app
