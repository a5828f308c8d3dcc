// Shared pieces of the siloflux command line: exit codes, the --db option, signal handling.
#pragma once

#include <CLI/CLI.hpp>

#include <atomic>
#include <functional>
#include <stdexcept>
#include <string>

namespace siloflux::app {

// Exit codes of every command.
inline constexpr int exit_ok = 0;
inline constexpr int exit_failure = 1;  // runtime failure (also: a trial that did not complete)
inline constexpr int exit_usage = 2;    // bad usage or bad input

// A bad argument or input found after parsing: exit code 2.
class UsageError : public std::runtime_error {
  public:
    using std::runtime_error::runtime_error;
};

using Action = std::function<int()>;

// Adds --db FILE (default: db::default_database_path()) to `cmd`.
void add_db_option(CLI::App* cmd, std::string& path);

// The command line that is running, shell-quoted: stored with each trial it records.
extern std::string command_line;

// Set by SIGINT and SIGTERM once install_signal_handlers() has run.
extern std::atomic<bool> interrupted;
void install_signal_handlers();

// Parses "a,b" into two numbers; throws UsageError naming `what`.
std::pair<double, double> parse_pair(const std::string& text, const std::string& what);

void register_acquisition_commands(CLI::App& app, Action& action);
void register_database_commands(CLI::App& app, Action& action);
void register_demo_command(CLI::App& app, Action& action);
void register_report_command(CLI::App& app, Action& action);
void register_dem_command(CLI::App& app, Action& action);
void register_simulate_command(CLI::App& app, Action& action);
void register_import_commands(CLI::App& app, Action& action);
void register_liggghts_command(CLI::App& app, Action& action);
void register_serve_command(CLI::App& app, Action& action);

}  // namespace siloflux::app
