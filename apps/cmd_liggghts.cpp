// liggghts export / import: the flags, and what each prints.
#include <fmt/format.h>
#include <CLI/CLI.hpp>

#include <memory>

#include "apps/cli.hpp"
#include "pipeline/liggghts.hpp"

namespace siloflux::app {

namespace {

struct ExportArgs {
    std::string scenario, dir;
    double fill_s = 1.5;
    bool force = false;
};

int run_export(const ExportArgs& x) {
    pipeline::DemArgs a;
    a.from_json(pipeline::read_json_file(x.scenario, "scenario"), x.scenario);
    auto deck = pipeline::make_liggghts_deck(a, x.fill_s);
    pipeline::write_deck(deck, x.dir, x.force);
    fmt::print("wrote a LIGGGHTS deck for {} grains (D = {:g} mm, d = {:g} mm) to {}/\n",
               deck.manifest["grains"].get<int>(), a.D_mm, a.d_mm, x.dir);
    if (!a.no_recycle)
        fmt::print(
            "note: LIGGGHTS does not recycle grains; the discharge lasts as long as the fill of {} "
            "grains does\n",
            deck.manifest["grains"].get<int>());
    if (a.fill != "pack")
        fmt::print(
            "note: the deck inserts all the grains at once and lets them fall for {:g} s, as `dem "
            "run --fill pack "
            "--fall-s {:g}` does; it does not rain them in layer by layer (its manifest says "
            "\"fill\": \"pack\")\n",
            x.fill_s, x.fill_s);
    fmt::print(
        "run it with:  cd {} && liggghts -in in.silo   (or mpirun -np N liggghts -in in.silo)\n",
        x.dir);
    fmt::print("then:         siloflux liggghts import {} --db FILE\n", x.dir);
    return exit_ok;
}

struct ImportArgs {
    std::string dir, db, grain, aperture, silo;
    bool json = false;
};

int run_import(const ImportArgs& x) {
    auto r =
        pipeline::import_liggghts_run({x.dir, x.db, x.grain, x.aperture, x.silo, command_line});
    nlohmann::json out = {{"trial_id", r.trial_id},
                          {"samples", r.samples},
                          {"snapshots", r.snapshots},
                          {"dem", r.dem},
                          {"trial", r.analysis.json()}};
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
        l->add_subcommand("export", "write a LIGGGHTS deck (in.silo, STL meshes) for a scenario");
    e->add_option("scenario", x->scenario,
                  "scenario JSON: the `dem run` flags as keys (docs/simulation.md)")
        ->required();
    e->add_option("dir", x->dir, "folder to write the deck into")->required();
    e->add_option("--fill-s", x->fill_s, "simulated seconds for the grains to rain in and settle")
        ->capture_default_str();
    e->add_flag("--force", x->force, "write into a folder that is not empty");
    e->callback([x, &action] { action = [x] { return run_export(*x); }; });
    auto i = std::make_shared<ImportArgs>();
    auto* im = l->add_subcommand(
        "import", "store a finished LIGGGHTS run of an exported deck as a trial (source liggghts)");
    im->add_option("dir", i->dir, "the deck's folder, after `liggghts -in in.silo`")->required();
    add_db_option(im, i->db);
    im->add_option("--grain", i->grain, "catalog grain (its d must match the run's)");
    im->add_option("--aperture", i->aperture, "catalog aperture (its D must match the run's)");
    im->add_option("--silo", i->silo, "catalog silo");
    im->add_flag("--json", i->json, "print JSON");
    im->callback([i, &action] { action = [i] { return run_import(*i); }; });
}

}  // namespace siloflux::app
