// liggghts export / import: the flags, and what each prints.
#include <fmt/format.h>
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cmath>
#include <map>
#include <memory>

#include "apps/cli.hpp"
#include "pipeline/liggghts.hpp"
#include "pipeline/liggghts_campaign.hpp"

namespace siloflux::app {

namespace {

using pipeline::CaseState;

struct ExportArgs {
    std::string scenario, dir, campaign;
    double fill_s = 1.5;
    pipeline::SlurmSettings slurm;
    bool force = false;
};

// What a deck does otherwise than the mini-DEM would with the same keys.
void print_deck_notes(const pipeline::DemArgs& a, double fill_s) {
    if (!a.no_recycle)
        fmt::print(
            "note: LIGGGHTS does not recycle grains; the discharge lasts as long as the fill "
            "does (its manifest says \"no-recycle\": true)\n");
    if (a.fill != sim::dem::SiloConfig::FillMode::pack)
        fmt::print(
            "note: the deck inserts all the grains at once and lets them fall for {:g} s, as `dem "
            "run --fill pack --fall-s {:g}` does; it does not rain them in layer by layer (its "
            "manifest says \"fill\": \"pack\")\n",
            fill_s, fill_s);
}

int run_campaign_export(const ExportArgs& x) {
    auto c = pipeline::SimCampaign::read(x.campaign);
    auto cases = pipeline::export_liggghts_campaign(c, {x.dir, x.fill_s, x.slurm, x.force});
    int most = 0, least = cases.front().grains;
    long long all = 0;
    for (const auto& e : cases) {
        most = std::max(most, e.grains);
        least = std::min(least, e.grains);
        all += e.grains;
    }
    fmt::print(
        "wrote campaign {}: {} cases ({} grains, {} repeats), {} to {} grains each, {} in all, to "
        "{}/\n",
        c.name, cases.size(), c.grains.size(), c.repeats, least, most, all, x.dir);
    for (const auto& e : cases)
        fmt::print("  {:<28} {}  D/d = {:.2f}, {} grains, seed {}\n", e.c.key, e.folder,
                   e.c.D_mm / e.c.grain->d_mm, e.grains, e.c.seed);
    print_deck_notes(pipeline::case_dem_args(c, cases.front().c), x.fill_s);
    fmt::print("run it here:       {}/{} [-j CASES_AT_ONCE] [-n RANKS]\n", x.dir,
               pipeline::run_local_name);
    fmt::print(
        "or on a cluster:   {}/{}   (the array job: {} tasks of {} rank(s), {} each; then the "
        "import; edit the #SBATCH lines of {} first)\n",
        x.dir, pipeline::submit_name, cases.size(), x.slurm.ranks, x.slurm.time,
        pipeline::sbatch_name);
    fmt::print("then, or here:     siloflux liggghts import {} --db FILE\n", x.dir);
    return exit_ok;
}

int run_export(ExportArgs x, CLI::App* cmd) {
    if (!x.campaign.empty()) {
        // One positional with --campaign: the folder (CLI11 fills the first, `scenario`).
        if (!x.dir.empty())
            throw UsageError(fmt::format(
                "--campaign takes the place of the scenario: give only the folder, not '{}' and "
                "'{}'",
                x.scenario, x.dir));
        if (x.scenario.empty()) throw UsageError("--campaign needs the folder to write into");
        x.dir = x.scenario;
        return run_campaign_export(x);
    }
    for (const char* f : {"--ranks", "--time", "--partition", "--account"})
        if (cmd->count(f))
            throw UsageError(fmt::format(
                "{} is a Slurm setting of a campaign's array job: it goes with --campaign", f));
    if (x.scenario.empty() || x.dir.empty())
        throw UsageError(
            "liggghts export needs a scenario and a folder (or --campaign FILE and a folder)");
    auto [a, deck] = pipeline::make_scenario_deck(x.scenario, x.fill_s);
    pipeline::write_deck(deck, x.dir, x.force);
    fmt::print("wrote a LIGGGHTS deck for {} grains (D = {:g} mm, d = {:g} mm) to {}/\n",
               deck.manifest["grains"].get<int>(), a.D_mm, a.d_mm, x.dir);
    print_deck_notes(a, x.fill_s);
    fmt::print(
        "run it with:  cd {} && liggghts -in in.silo   (or mpirun -np N liggghts -in in.silo)\n",
        x.dir);
    fmt::print("then:         siloflux liggghts import {} --db FILE\n", x.dir);
    return exit_ok;
}

struct ImportArgs {
    std::string dir, db, grain, aperture, silo;
    bool json = false, no_pictures = false, partial = false, again = false;
};

int run_campaign_import(const ImportArgs& x) {
    for (const auto* f : {&x.grain, &x.aperture, &x.silo})
        if (!f->empty())
            throw UsageError(fmt::format(
                "{} is a campaign export: its cases take grain, aperture and silo from the "
                "campaign (sim-... entries); leave out --grain, --aperture and --silo",
                x.dir));
    pipeline::CampaignImportOptions o{
        x.dir, x.db, command_line, slice_picture_maker(x.no_pictures), {}};
    o.on_case = [json = x.json](const pipeline::CaseImportOutcome& oc) {
        if (oc.run) warn_no_pictures(oc.c.key, oc.run->pictures_error);
        if (json) return;
        if (oc.state == pipeline::CaseState::imported && oc.run->analysis.flux.ok) {
            const auto& r = *oc.run;
            double own = r.dem["Q_kg_s"].is_number() ? r.dem["Q_kg_s"].get<double>() : NAN;
            fmt::print(
                "{:<28} imported     trial {:<5} D/d {:>6.2f}  Q = {:.5f} ± {:.5f} kg/s "
                "(LIGGGHTS' own {:.5f})\n",
                oc.c.key, r.trial_id, oc.c.D_mm / oc.c.grain->d_mm, r.analysis.flux.Q_kg_s,
                r.analysis.flux.Q_se_kg_s, own);
        } else if (oc.state == pipeline::CaseState::imported) {
            fmt::print("{:<28} imported     trial {:<5} no flux: {}\n", oc.c.key, oc.run->trial_id,
                       oc.run->analysis.flux.message);
        } else {
            fmt::print("{:<28} {:<12} {}\n", oc.c.key, pipeline::to_string(oc.state), oc.message);
            if (!oc.log_tail.empty()) {
                fmt::print("    the end of its log:\n");
                std::string line;
                for (char ch : oc.log_tail) {
                    if (ch != '\n') {
                        line += ch;
                        continue;
                    }
                    fmt::print("    | {}\n", line);
                    line.clear();
                }
            }
        }
        std::fflush(stdout);
    };
    if (!x.json) fmt::print("campaign export {} into {}\n", x.dir, x.db);
    auto r = pipeline::import_liggghts_campaign(o);
    std::map<pipeline::CaseState, int> n;
    nlohmann::json cases = nlohmann::json::array();
    for (const auto& oc : r.cases) {
        ++n[oc.state];
        nlohmann::json j = {{"case", oc.c.key}, {"state", oc.state}, {"message", oc.message}};
        if (oc.trial_id) j["trial_id"] = *oc.trial_id;
        if (!oc.log_tail.empty()) j["log_tail"] = oc.log_tail;
        if (oc.run) {
            j["trial"] = oc.run->analysis.json();
            j["pictures"] = oc.run->pictures;
            if (!oc.run->pictures_error.empty()) j["pictures_error"] = oc.run->pictures_error;
        }
        cases.push_back(j);
    }
    if (x.json) {
        fmt::print("{}\n", nlohmann::json{{"campaign", r.campaign.name}, {"cases", cases}}.dump(2));
    } else {
        fmt::print(
            "campaign {}: {} imported, {} in the database before, {} unfinished, {} failed (of "
            "{})\n",
            r.campaign.name, n[CaseState::imported], n[CaseState::done_before],
            n[CaseState::unfinished], n[CaseState::failed], r.cases.size());
        if (n[CaseState::imported] + n[CaseState::done_before] > 0)
            fmt::print("analyse:  siloflux analyze --db {} --campaign --source liggghts\n", x.db);
    }
    // Unfinished cases are a campaign still running; a failed one needs a look.
    return n[CaseState::failed] > 0 ? exit_failure : exit_ok;
}

int run_import(const ImportArgs& x) {
    if (pipeline::is_campaign_folder(x.dir)) return run_campaign_import(x);
    auto r = pipeline::import_liggghts_run(
        {x.dir, x.db, x.grain, x.aperture, x.silo, command_line, nlohmann::json::object(),
         slice_picture_maker(x.no_pictures), x.partial, x.again});
    warn_no_pictures(fmt::format("trial {}", r.trial_id), r.pictures_error);
    nlohmann::json out = {{"trial_id", r.trial_id},     {"samples", r.samples},
                          {"snapshots", r.snapshots},   {"dem", r.dem},
                          {"trial", r.analysis.json()}, {"pictures", r.pictures}};
    if (!r.pictures_error.empty()) out["pictures_error"] = r.pictures_error;
    if (x.json) {
        fmt::print("{}\n", out.dump(2));
    } else {
        fmt::print(
            "trial {} (source liggghts): {} samples of M_out(t) over {:.2f} s, {} aperture "
            "snapshots\n",
            r.trial_id, r.samples, r.duration_s, r.snapshots);
        if (r.analysis.flux.ok)
            fmt::print(
                "Q = {:.5f} ± {:.5f} kg/s ({} window); phi_A = {:.3f}, flux from the fields {:.5f} "
                "kg/s\n",
                r.analysis.flux.Q_kg_s, r.analysis.flux.Q_se_kg_s,
                analysis::to_string(r.analysis.flux.rule), r.phi_A, r.flux_from_fields_kg_s);
        else
            fmt::print("no flux: {}\n", r.analysis.flux.message);
    }
    return exit_ok;
}

}  // namespace

void register_liggghts_command(CLI::App& app, Action& action) {
    auto* l = app.add_subcommand(
        "liggghts", "runs beyond one machine: write a LIGGGHTS deck, import its results");
    l->require_subcommand(1);
    auto x = std::make_shared<ExportArgs>();
    auto* e =
        l->add_subcommand("export",
                          "write a LIGGGHTS deck (in.silo, STL meshes) for a scenario, or one per "
                          "case of a campaign with the scripts that run them");
    e->add_option("scenario", x->scenario,
                  "scenario JSON: the `dem run` flags as keys (docs/simulation.md); with "
                  "--campaign, leave it out");
    e->add_option("dir", x->dir, "folder to write the deck (or the campaign's decks) into");
    e->add_option("--campaign", x->campaign,
                  "a campaign file, as `simulate --campaign` reads: one deck per case, "
                  "run-local.sh and a Slurm array job");
    e->add_option("--fill-s", x->fill_s, "simulated seconds for the grains to rain in and settle")
        ->capture_default_str();
    e->add_option("--ranks", x->slurm.ranks, "with --campaign: MPI ranks per case in the Slurm job")
        ->capture_default_str();
    e->add_option("--time", x->slurm.time,
                  "with --campaign: each Slurm task's time limit (H:MM:SS, D-HH:MM:SS)")
        ->capture_default_str();
    e->add_option("--partition", x->slurm.partition, "with --campaign: the Slurm partition");
    e->add_option("--account", x->slurm.account, "with --campaign: the Slurm account");
    e->add_flag("--force", x->force, "write into a folder that is not empty");
    e->callback([x, e, &action] { action = [x, e] { return run_export(*x, e); }; });
    auto i = std::make_shared<ImportArgs>();
    auto* im = l->add_subcommand(
        "import",
        "store a finished LIGGGHTS run of an exported deck (or a campaign's finished runs) as "
        "trials (source liggghts)");
    im->add_option("dir", i->dir,
                   "the deck's folder, after `liggghts -in in.silo`; or a campaign's folder "
                   "(every finished case not yet in the database)")
        ->required();
    add_db_option(im, i->db);
    im->add_option("--grain", i->grain, "catalog grain (its d must match the run's)");
    im->add_option("--aperture", i->aperture, "catalog aperture (its D must match the run's)");
    im->add_option("--silo", i->silo, "catalog silo");
    im->add_flag("--partial", i->partial,
                 "store a run that ended before its deck's end (cut off by a time limit or a kill) "
                 "as an interrupted trial; without it such a run is refused");
    im->add_flag("--again", i->again,
                 "store a run imported before again, marked as a copy of the first (without it "
                 "the same manifest and mass file are refused)");
    im->add_flag("--json", i->json, "print JSON");
    im->add_flag("--no-pictures", i->no_pictures,
                 "store no pictures with the trials (by default: the deck's three slices through "
                 "the axis, shown on the dashboard's trial page)");
    im->callback([i, &action] { action = [i] { return run_import(*i); }; });
}

}  // namespace siloflux::app
