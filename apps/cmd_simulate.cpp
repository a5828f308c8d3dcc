// simulate: a DEM discharge behind a simulated balance, recorded through the same path as a
// bench trial (balance model -> simulated balance -> serial driver -> database -> analysis), one
// trial or a campaign of them.
#include <fmt/format.h>
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>

#include "apps/cli.hpp"
#include "pipeline/campaign_analysis.hpp"
#include "pipeline/json_file.hpp"
#include "pipeline/liggghts_campaign.hpp"
#include "pipeline/sim_campaign.hpp"
#include "pipeline/simulation.hpp"

namespace siloflux::app {

namespace {

struct SimulateCommand {
    pipeline::SimulateArgs args;
    std::string campaign;
    int jobs = 0;
    bool no_pictures = false;
    std::string only_case;
    pipeline::DemSlurmExportOptions slurm;  // --export-slurm DIR and its settings
};

// Says why a trial has no pictures, if it says (record_simulated_trial's "pictures_error").
void warn_pictures(const nlohmann::json& out, const std::string& trial) {
    if (out.contains("pictures_error"))
        warn_no_pictures(trial, out["pictures_error"].get<std::string>());
}

// The command that analyses the campaign, checked by running it without storing: a campaign
// that cannot estimate phi_ff itself (no group above the D/d threshold and too few groups for
// the joint fit) is told so, with the flag it needs; one whose windows are all curved (small,
// short runs drain unsteadily), that --accept-curved takes them, and why they were left out.
void print_trial(const nlohmann::json& out) {
    const auto& tr = out["trial"];
    if (!out["ok"].get<bool>()) {
        fmt::print("trial {} recorded; no flux: {}\n", out["trial_id"].get<long>(),
                   tr.contains("message") ? tr["message"].get<std::string>() : std::string("?"));
        return;
    }
    double q = tr["Q_kg_s"].get<double>(), se = tr["Q_se_kg_s"].get<double>();
    fmt::print("trial {} recorded through {} ({} samples)\n", out["trial_id"].get<long>(),
               out["port"].get<std::string>(), out["samples"].get<long>());
    if (out["dem_flux_same_interval_kg_s"].is_number()) {
        double own = out["dem_flux_same_interval_kg_s"].get<double>();
        fmt::print(
            "analysed Q = {:.5f} ± {:.5f} kg/s ({} window); the DEM's own flux over the same "
            "interval "
            "{:.5f} kg/s ({:+.2f} %); the DEM's Q over its own window {}\n",
            q, se, tr["window"]["rule"].get<std::string>(), own, 100 * (q / own - 1),
            out["dem"]["Q_kg_s"].is_number()
                ? fmt::format("{:.5f} kg/s", out["dem"]["Q_kg_s"].get<double>())
                : std::string("-"));
    }
}

int run_one(SimulateCommand& s, CLI::App* cmd) {
    pipeline::SimulateArgs& a = s.args;
    // A scenario file gives the defaults; flags given on the command line win.
    if (!a.scenario.empty()) {
        auto j = pipeline::read_json_file(a.scenario, "scenario");
        pipeline::DemArgs merged = a.dem;
        merged.from_json(j, a.scenario);
        auto given = [&](const char* flag) { return cmd->count(flag) > 0; };
        if (given("--d")) merged.d_mm = a.dem.d_mm;
        if (given("--d-std")) merged.d_std_mm = a.dem.d_std_mm;
        if (given("--D")) merged.D_mm = a.dem.D_mm;
        if (given("--silo-d")) merged.silo_d_mm = a.dem.silo_d_mm;
        if (given("--grains")) merged.grains = a.dem.grains;
        if (given("--fill-kg")) merged.fill_kg = a.dem.fill_kg;
        if (given("--discharge-s")) merged.discharge_s = a.dem.discharge_s;
        if (given("--seed")) merged.seed = a.dem.seed;
        if (given("--threads")) merged.threads = a.dem.threads;
        a.dem = merged;
        if (j.contains("balance")) {
            pipeline::SimulateArgs from_file = a;
            from_file.balance_from_json(j["balance"], a.scenario);
            if (!given("--drop-height-mm")) a.drop_height_mm = from_file.drop_height_mm;
            if (!given("--filter-tau")) a.filter_tau_s = from_file.filter_tau_s;
            if (!given("--open-at")) a.open_at_s = from_file.open_at_s;
            if (!given("--noise-g")) a.noise_g = from_file.noise_g;
        }
        pipeline::names_from_scenario(j, a.scenario, a.grain, a.aperture, a.silo);
    }
    a.command = command_line;
    a.interrupt_reason = interrupt_reason;
    auto prepared = pipeline::prepare_simulated_trial(a);  // everything checked before the DEM runs
    install_signal_handlers();
    auto cfg = a.dem.config();
    if (!a.quiet)
        fmt::print(stderr, "simulating {} grains through D = {} mm ...\n", cfg.grains, a.dem.D_mm);
    auto run = pipeline::run_dem(a.dem, !a.quiet, interrupted);
    auto out = pipeline::record_simulated_trial(prepared, run, interrupted,
                                                slice_picture_maker(s.no_pictures));
    warn_pictures(out, fmt::format("trial {}", out["trial_id"].get<long>()));
    if (out["status"] != db::to_string(db::TrialStatus::complete)) {
        fmt::print(stderr, "trial {} ended {}: {}\n", out["trial_id"].get<long>(),
                   out["status"].get<std::string>(), out["reason"].get<std::string>());
        return exit_failure;
    }
    if (a.json)
        fmt::print("{}\n", out.dump(2));
    else
        print_trial(out);
    return out["ok"].get<bool>() ? exit_ok : exit_failure;
}

int run_campaign(SimulateCommand& s, CLI::App* cmd) {
    // A campaign takes its DEM and balance settings from its file; the single-trial flags would
    // be silently ignored, so they are refused.
    for (const auto* opt : cmd->get_options()) {
        std::string name = opt->get_name();
        if (opt->count() == 0) continue;
        if (name == "--campaign" || name == "--db" || name == "--jobs" || name == "--transport" ||
            name == "--json" || name == "--quiet" || name == "--no-pictures" || name == "--case" ||
            name == "--threads")
            continue;
        if (name == "--export-slurm" || name == "--cpus-per-task" || name == "--time" ||
            name == "--partition" || name == "--account" || name == "--force") {
            if (s.slurm.dir.empty())
                throw UsageError(fmt::format("{} goes with --export-slurm DIR", name));
            continue;
        }
        throw UsageError(
            fmt::format("{} does not go with --campaign: a campaign's settings are in its file "
                        "(\"base\"; see docs/simulation.md)",
                        name));
    }
    auto c = pipeline::SimCampaign::read(s.campaign);
    if (!s.slurm.dir.empty()) {
        if (cmd->count("--db")) s.slurm.db = s.args.db;
        s.slurm.siloflux = std::filesystem::read_symlink("/proc/self/exe").string();
        const auto cases = pipeline::export_dem_slurm_campaign(c, s.slurm);
        const auto dir = std::filesystem::absolute(s.slurm.dir).lexically_normal().string();
        fmt::print(
            "campaign {}: {} case{} as a Slurm array in {}, {} core{} a task\n"
            "  submit:   {}/{}   (the array, then the sync of its tasks into one database)\n"
            "  or:       sbatch {}/{}\n",
            c.name, cases.size(), cases.size() == 1 ? "" : "s", dir, s.slurm.cpus_per_task,
            s.slurm.cpus_per_task == 1 ? "" : "s", dir, pipeline::submit_name, dir,
            pipeline::dem_sbatch_name);
        return exit_ok;
    }
    if (s.jobs < 0)
        throw UsageError(
            fmt::format("--jobs must be >= 0 (0: the cores available), not {}", s.jobs));
    pipeline::CampaignRunOptions o;
    o.db = s.args.db;
    o.jobs = s.jobs;
    if (cmd->count("--transport")) o.transport = s.args.transport;
    o.quiet = s.args.quiet;
    o.command = command_line;
    o.interrupt = &interrupted;
    o.interrupt_reason = interrupt_reason;
    o.pictures = slice_picture_maker(s.no_pictures);
    o.only_case = s.only_case;
    if (cmd->count("--threads")) {
        if (s.args.dem.threads < 1)
            throw UsageError(
                fmt::format("--threads must be at least 1, not {}", s.args.dem.threads));
        o.threads = s.args.dem.threads;
    }
    const std::size_t total = s.only_case.empty() ? pipeline::campaign_cases(c).size() : 1;
    if (!s.args.quiet && !s.args.json) {
        fmt::print("campaign {}: {} grains, {} repeats, {} cases into {}\n", c.name,
                   c.grains.size(), c.repeats, total, o.db);
        fmt::print("{:<24} {:>6} {:>6} {:>12} {:>12} {:>9}\n", "case", "trial", "D/d", "fitted Q",
                   "DEM's own", "diff");
        std::fflush(stdout);
    }
    std::size_t n = 0;
    o.on_case = [&](const pipeline::CampaignOutcome& oc) {
        ++n;
        warn_pictures(oc.result, oc.c.key);
        if (s.args.quiet || s.args.json) return;
        if (oc.state == pipeline::CaseState::done_before) {
            fmt::print("{:<24} {:>6} {:>6.2f}   done before\n", oc.c.key,
                       oc.result["trial_id"].get<long>(), oc.c.D_mm / oc.c.grain->d_mm);
        } else if (oc.state == pipeline::CaseState::failed) {
            fmt::print("{:<24} failed: {}\n", oc.c.key, oc.message);
        } else {
            const auto& r = oc.result;
            const bool both = r["ok"].get<bool>() && r["dem_flux_same_interval_kg_s"].is_number();
            const std::string resumed =
                r.value("resumed", nlohmann::json()).is_object()
                    ? fmt::format("  (resumed at {:.2f} s from its checkpoint)",
                                  r["resumed"]["at_s"].get<double>())
                    : "";
            if (!both) {
                // A clogged or flowless case is a result: said in words, not as nan.
                const auto& t = r.value("trial", nlohmann::json::object());
                fmt::print("{:<24} {:>6} {:>6.2f}   no flux: {}   [{}/{}]{}\n", oc.c.key,
                           r["trial_id"].get<long>(), oc.c.D_mm / oc.c.grain->d_mm,
                           t.is_object() && t.contains("message") && t["message"].is_string()
                               ? t["message"].get<std::string>()
                               : oc.message,
                           n, total, resumed);
            } else {
                const double q = r["trial"]["Q_kg_s"].get<double>(),
                             own = r["dem_flux_same_interval_kg_s"].get<double>();
                fmt::print(
                    "{:<24} {:>6} {:>6.2f} {:>7.5f} kg/s {:>7.5f} kg/s {:>+8.2f} %   [{}/{}]{}\n",
                    oc.c.key, r["trial_id"].get<long>(), oc.c.D_mm / oc.c.grain->d_mm, q, own,
                    100 * (q / own - 1), n, total, resumed);
            }
        }
        std::fflush(stdout);
    };
    o.on_packing = [&](const std::string& file) {
        if (s.args.quiet || s.args.json) return;
        fmt::print("made the packing {}\n", file);
        std::fflush(stdout);
    };
    auto outcomes = pipeline::run_sim_campaign(c, o);
    std::size_t failed = 0, done = 0, before = 0;
    nlohmann::json cases = nlohmann::json::array();
    for (const auto& oc : outcomes) {
        failed += oc.state == pipeline::CaseState::failed;
        done += oc.state == pipeline::CaseState::recorded;
        before += oc.state == pipeline::CaseState::done_before;
        cases.push_back({{"case", oc.c.key},
                         {"state", oc.state},
                         {"message", oc.message},
                         {"D_mm", oc.c.D_mm},
                         {"d_mm", oc.c.grain->d_mm},
                         {"seed", oc.c.seed},
                         {"result", oc.result}});
    }
    const bool cut_short = outcomes.size() < total;
    if (s.args.json) {
        fmt::print("{}\n", nlohmann::json{{"campaign", c.name},
                                          {"db", o.db},
                                          {"cases", cases},
                                          {"recorded", done},
                                          {"done_before", before},
                                          {"failed", failed},
                                          {"not_run", total - outcomes.size()}}
                               .dump(2));
    } else if (!s.args.quiet) {
        fmt::print("campaign {}: {} recorded now, {} done before, {} failed{}\n", c.name, done,
                   before, failed,
                   cut_short
                       ? fmt::format(", {} not run (interrupted: run the same command to go on)",
                                     total - outcomes.size())
                       : std::string());
        if (!s.only_case.empty()) {
            // One case of many (a Slurm array's task): its database goes into the campaign's.
            fmt::print(
                "case {} is in {}: bring it together with the other cases' (siloflux "
                "sync TASK.db ... --into CAMPAIGN.db), then analyse that\n",
                s.only_case, o.db);
        } else if (!cut_short && failed == 0) {
            auto d = open_for_reading(o.db);
            fmt::print("{}", pipeline::campaign_analysis_hint(d, o.db));
        }
    }
    return failed || cut_short ? exit_failure : exit_ok;
}

}  // namespace

void register_simulate_command(CLI::App& app, Action& action) {
    auto s = std::make_shared<SimulateCommand>();
    pipeline::SimulateArgs* a = &s->args;
    auto* c = app.add_subcommand(
        "simulate",
        "run the DEM, then record its discharge from a simulated balance through the real driver "
        "into the "
        "database and analyse it; or a whole campaign of such trials (--campaign)");
    c->add_option("--scenario", a->scenario,
                  "JSON file whose keys are the `dem run` flags (and a \"balance\" object)");
    c->add_option("--campaign", s->campaign,
                  "JSON file: grains x apertures x repeats (docs/simulation.md); cases already "
                  "recorded are skipped, "
                  "so the same command goes on after a crash");
    c->add_option("--jobs", s->jobs, "campaign: cases at once (0: the cores available)")
        ->capture_default_str();
    add_dem_options(c, a->dem);
    add_db_option(c, a->db);
    c->add_option("--grain", a->grain, "catalog grain for the trial (its d must match --d)");
    c->add_option("--aperture", a->aperture,
                  "catalog aperture for the trial (its D must match --D)");
    c->add_option("--silo", a->silo, "catalog silo for the trial");
    add_choice_option(
        c, "--transport",
        [a](const std::string& v) {
            const auto t = pipeline::parse_transport(v);
            if (t) a->transport = *t;
            return t.has_value();
        },
        "pty or memory", pipeline::to_string(a->transport),
        "pty: a simulated balance on a pseudo-terminal, in real time (the bench's path); memory: "
        "an in-memory stream on a simulated clock, as fast as the machine allows (campaigns' "
        "default)");
    c->add_option("--drop-height-mm", a->drop_height_mm,
                  "balance model: fall from the aperture to the container")
        ->capture_default_str();
    c->add_option("--filter-tau", a->filter_tau_s, "balance model: filter time constant, s")
        ->capture_default_str();
    c->add_option("--open-at", a->open_at_s,
                  "balance model: seconds of recording before the opening")
        ->capture_default_str();
    c->add_option("--noise-g", a->noise_g, "balance: reading noise, g")->capture_default_str();
    c->add_flag("--json", a->json, "print JSON");
    c->add_flag("--quiet", a->quiet, "no progress output");
    c->add_option("--case", s->only_case,
                  "campaign: run only the case of this key (grain-D<D>-r<repeat>: a Slurm "
                  "array's task)");
    c->add_option("--export-slurm", s->slurm.dir,
                  "campaign: write it as a Slurm array into this folder (one task a case, a "
                  "database a task, then `sync` into one) instead of running it");
    c->add_option("--cpus-per-task", s->slurm.cpus_per_task,
                  "--export-slurm: cores (OpenMP threads) per case")
        ->capture_default_str();
    c->add_option("--time", s->slurm.time, "--export-slurm: each task's time limit")
        ->capture_default_str();
    c->add_option("--partition", s->slurm.partition, "--export-slurm: the Slurm partition");
    c->add_option("--account", s->slurm.account, "--export-slurm: the Slurm account");
    c->add_flag("--force", s->slurm.force, "--export-slurm: write into a folder that is not empty");
    c->add_flag("--no-pictures", s->no_pictures,
                "store no pictures with the trial (by default: three slices through the axis, "
                "shown on the dashboard's trial page; about 0.3 MB a trial)");
    c->callback([s, c, &action] {
        action = [s, c] {
            if (!s->campaign.empty()) {
                if (!s->args.scenario.empty())
                    throw UsageError("give --scenario or --campaign, not both");
                return run_campaign(*s, c);
            }
            return run_one(*s, c);
        };
    });
}

}  // namespace siloflux::app
