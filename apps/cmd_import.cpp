// import (raw captures, CSV files, siloflux's exports), reparse, replay: the flags, then
// pipeline/trial_import.
#include <fmt/format.h>
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <memory>

#include "apps/cli.hpp"
#include "pipeline/trial_import.hpp"

namespace siloflux::app {

namespace {

struct ImportArgs {
    pipeline::ImportOptions o;
    bool json = false;
};

int run_import(const ImportArgs& a) {
    auto o = a.o;
    o.command = command_line;
    const auto results = pipeline::import_file(o);
    if (a.json) {
        nlohmann::json out = nlohmann::json::array();
        for (const auto& r : results)
            out.push_back({{"trial_id", r.trial_id},
                           {"uid", r.uid},
                           {"status", r.status},
                           {"samples", r.samples},
                           {"bad_lines", r.bad_lines},
                           {"events", r.events},
                           {"pictures", r.pictures},
                           {"analyses", r.analyses},
                           {"source", r.source},
                           {"copy_of_uid", r.copy_of_uid.empty() ? nlohmann::json(nullptr)
                                                                 : nlohmann::json(r.copy_of_uid)},
                           {"whole", r.whole},
                           {"format", r.format}});
        fmt::print("{}\n", (out.size() == 1 ? out[0] : out).dump(2));
        return exit_ok;
    }
    for (const auto& r : results)
        fmt::print("trial {} ({}): {} samples, {} bad lines, {} events from {} ({}){}{}\n",
                   r.trial_id, r.uid, r.samples, r.bad_lines, r.events, o.file, r.format,
                   r.copy_of_uid.empty() ? "" : fmt::format(", a copy of {}", r.copy_of_uid),
                   r.whole ? fmt::format(", kept whole: {}, {} analysis records",
                                         db::to_string(r.status), r.analyses)
                           : "");
    return exit_ok;
}

struct ReplayArgs {
    pipeline::ReplayOptions o;
    std::string symlink;
    bool json = false, to_pty = false, speed_given = false;
};

int run_replay(const ReplayArgs& a) {
    if (a.o.max && a.speed_given) throw UsageError("give --speed or --max, not both");
    if (!a.symlink.empty() && !a.to_pty)
        throw UsageError("--symlink names the pseudo-terminal of --to-pty: give --to-pty too");
    auto o = a.o;
    o.command = command_line;
    if (a.to_pty) {
        pipeline::replay_to_pty(o, a.symlink, interrupted);
        return exit_ok;
    }
    const auto r = pipeline::replay_in_process(o, interrupted, interrupt_reason);
    if (!r.complete) return exit_failure;
    if (a.json)
        fmt::print("{}\n", nlohmann::json{{"trial_id", r.trial_id},
                                          {"uid", r.uid},
                                          {"replay_of", r.replay_of},
                                          {"samples", r.samples},
                                          {"bad_lines", r.bad_lines}}
                               .dump(2));
    else
        fmt::print("trial {} ({}): replay of trial {}, {} samples\n", r.trial_id, r.uid,
                   r.replay_of, r.samples);
    return exit_ok;
}

}  // namespace

void register_import_commands(CLI::App& app, Action& action) {
    auto add_import = [&](const char* name, const char* help, bool reparse) {
        auto a = std::make_shared<ImportArgs>();
        auto* c = app.add_subcommand(name, help);
        c->add_option("file", a->o.file,
                      reparse ? "a raw capture (acquire --capture)" : "a raw capture or a CSV file")
            ->required();
        add_db_option(c, a->o.db_path);
        if (reparse) {
            a->o.format = "capture";
            a->o.reparse = true;
            c->add_option("--trial", a->o.reparse_of,
                          "the trial the capture belongs to (default: the one the capture names); "
                          "the new trial is linked to it and takes its grain, aperture and silo");
        } else {
            c->add_option("--format", a->o.format,
                          "auto, capture, csv or json (siloflux's JSON export)")
                ->capture_default_str();
            c->add_option("--time-col", a->o.csv.time_col,
                          "CSV: the time column, by name or number (1 the first; found by its name "
                          "otherwise)");
            c->add_option("--mass-col", a->o.csv.mass_col,
                          "CSV: the mass column, by name or number (1 the first; found by its name "
                          "otherwise)");
            c->add_option("--time-unit", a->o.csv.time_unit,
                          "CSV: the time unit, s, ms, min or h (from the header otherwise; "
                          "else s, or epoch milliseconds found by their size)");
            c->add_option("--unit", a->o.csv.unit,
                          "CSV: the mass unit (from the header, a unit column or the values "
                          "otherwise; default g)");
        }
        c->add_option("--grain", a->o.grain, "grain batch (catalog name)");
        c->add_option("--aperture", a->o.aperture, "aperture (catalog name or D in mm)");
        c->add_option("--silo", a->o.silo, "silo (catalog name)");
        c->add_option("--fill-kg", a->o.fill_kg, "mass filled into the silo, kg");
        c->add_option("--operator", a->o.operator_name, "who ran the trial");
        c->add_option("--notes", a->o.notes, "free notes");
        if (!reparse)
            c->add_flag("--again", a->o.again,
                        "store a file imported before again, marked as a copy of the first "
                        "import (without it, the same bytes are refused)");
        c->add_flag("--json", a->json, "print JSON");
        c->callback([a, &action] { action = [a] { return run_import(*a); }; });
    };
    add_import(
        "import",
        "store a raw capture, a CSV file (time and mass columns; siloflux's export: each of its "
        "trials) or siloflux's JSON export as trials, in one go",
        false);
    add_import("reparse", "parse a raw capture again into a new trial (after a parser improvement)",
               true);

    auto r = std::make_shared<ReplayArgs>();
    auto* c = app.add_subcommand(
        "replay", "re-emit a recorded trial's balance lines into a new trial (source replay)");
    add_db_option(c, r->o.db_path);
    c->add_option("--trial", r->o.trial, "trial id or uid")->required();
    auto* speed = c->add_option("--speed", r->o.speed,
                                "N times faster than recorded (a copy recorded from --to-pty "
                                "keeps the speed: a campaign never mixes it with real-time trials)")
                      ->capture_default_str();
    c->add_flag("--max", r->o.max, "as fast as possible");
    c->add_flag("--to-pty", r->to_pty,
                "play the recording as a simulated balance on a pseudo-terminal (prints its path)");
    c->add_option("--symlink", r->symlink, "with --to-pty: also make this symlink to the device");
    c->add_flag("--json", r->json, "print JSON");
    c->callback([r, speed, &action] {
        r->speed_given = speed->count() > 0;
        action = [r] {
            install_signal_handlers();
            return run_replay(*r);
        };
    });
}

}  // namespace siloflux::app
