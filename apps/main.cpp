// siloflux: data acquisition and analysis for silo discharge experiments.
#include <fmt/format.h>
#include <malloc.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include <SQLiteCpp/Exception.h>

#include "apps/cli.hpp"
#include "config.hpp"
#include "core/errors.hpp"
#include "daq/ohaus_balance.hpp"

int main(int argc, char** argv) {
    using namespace siloflux::app;
    // Arrays of 256 KiB and more get mappings of their own, given back to the system when freed.
    // By default glibc raises that threshold after each such free (up to 32 MiB), and the DEM's
    // build and sort scratch then stayed in the heap after use: a 10^5-grain run peaked 12 %
    // higher (83 MB against 74; docs/dem.md, "Against LIGGGHTS at 10^5 grains"), no faster.
    mallopt(M_MMAP_THRESHOLD, 256 * 1024);
    spdlog::set_pattern("%^%l%$: %v");
    CLI::App app{fmt::format("siloflux {}: record, simulate and analyse silo discharges weighed "
                             "on an OHAUS Explorer balance",
                             siloflux::version_string),
                 "siloflux"};
    app.set_version_flag("--version", siloflux::version_string);
    app.require_subcommand(1);
    app.fallthrough(false);
    for (int i = 0; i < argc; ++i) {
        command_line += (i ? " " : "") + shell_quote(i == 0 ? "siloflux" : argv[i]);
    }
    Action action;
    register_acquisition_commands(app, action);
    register_database_commands(app, action);
    register_demo_command(app, action);
    register_report_command(app, action);
    register_dem_command(app, action);
    register_simulate_command(app, action);
    register_import_commands(app, action);
    register_liggghts_command(app, action);
    register_serve_command(app, action);
    try {
        app.parse(argc, argv);
    } catch (const CLI::CallForHelp& e) {
        return app.exit(e);
    } catch (const CLI::CallForAllHelp& e) {
        return app.exit(e);
    } catch (const CLI::CallForVersion& e) {
        return app.exit(e);
    } catch (const CLI::ParseError& e) {
        // An unknown command word shows up as "a subcommand is required": name the word.
        bool known = false;
        for (const auto* sub : app.get_subcommands({}))
            known = known || (argc > 1 && sub->get_name() == argv[1]);
        if (argc > 1 && argv[1][0] != '-' && !known) {
            fmt::print(stderr, "siloflux: unknown command '{}' (see siloflux --help)\n", argv[1]);
            return exit_usage;
        }
        app.exit(e);
        return exit_usage;
    }
    if (!action) {
        fmt::print(stderr, "{}", app.help());
        return exit_usage;
    }
    try {
        return action();
    } catch (const siloflux::InputError& e) {
        // every room's bad input (UsageError, daq::BadFile, db::BadInput, NotFound, ...)
        fmt::print(stderr, "siloflux: {}\n", e.what());
        return exit_usage;
    } catch (const std::invalid_argument& e) {
        fmt::print(stderr, "siloflux: {}\n", e.what());
        return exit_usage;
    } catch (const siloflux::daq::SetupError& e) {
        fmt::print(stderr, "siloflux: {}\n", e.what());
        return exit_failure;
    } catch (const SQLite::Exception& e) {
        fmt::print(stderr, "siloflux: database error: {}\n", e.what());
        return exit_failure;
    } catch (const std::exception& e) {
        fmt::print(stderr, "siloflux: {}\n", e.what());
        return exit_failure;
    }
}
