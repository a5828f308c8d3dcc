// Shared pieces of the siloflux command line: exit codes, the --db option, signal handling.
#pragma once

#include "analysis/flux_fit.hpp"
#include "core/errors.hpp"
#include "db/database.hpp"
#include "pipeline/dem_runner.hpp"
#include "pipeline/filter_args.hpp"
#include "pipeline/open_for_reading.hpp"
#include "report/numbers.hpp"

#include <atomic>
#include <functional>
#include <optional>
#include <stdexcept>
#include <string>

// CLI11 is included only where options are declared: its header costs every file that includes
// it about 15 s of compilation (its validators are built in each one).
namespace CLI {
class App;
class Validator;
}  // namespace CLI

namespace siloflux::app {

// Exit codes of every command.
inline constexpr int exit_ok = 0;
inline constexpr int exit_failure = 1;  // runtime failure (also: a trial that did not complete)
inline constexpr int exit_usage = 2;    // bad usage or bad input

// A bad argument or input found after parsing: exit code 2.
class UsageError : public InputError {
  public:
    using InputError::InputError;
};

using Action = std::function<int()>;

// Adds --db FILE (default: db::default_database_path()) to `cmd`.
void add_db_option(CLI::App* cmd, std::string& path);

// An option whose value is one of an enum's names: `set` stores the value named, or returns false
// for a name it does not know (refused: "--fill must be rain or pack, not 'x'"). `shown` is the
// default as --help shows it.
using ChoiceSetter = std::function<bool(const std::string&)>;
void add_choice_option(CLI::App* cmd, const std::string& name, ChoiceSetter set,
                       const std::string& names, const std::string& shown, const std::string& help);

// The check of an unsigned option (a seed): digits only. Without it CLI11 takes "-1" as
// 18446744073709551615.
CLI::Validator whole_number_check();

// `s` as one word for a POSIX shell: as it is when it is plain, else in single quotes (a quote
// inside as '\'').
std::string shell_quote(const std::string& s);

// The command line that is running, shell-quoted: stored with each trial it records.
extern std::string command_line;

// Set by SIGINT and SIGTERM once install_signal_handlers() has run.
extern std::atomic<bool> interrupted;
void install_signal_handlers();
// Which of them came, for a trial's stop: "the operator pressed Ctrl-C" (SIGINT) or "ended by
// SIGTERM (a service manager, kill, a shutdown)".
std::string interrupt_reason();

using pipeline::open_for_reading;
using pipeline::parse_pair;

using report::two_digits;
using report::value_with_error;

// --window-kg and --time-window: a window for every trial, or (neither given) each trial's
// own (a simulated trial's DEM window, the bench's otherwise). The same names, without the
// dashes, are the API's parameters.
struct WindowArgs {
    std::optional<std::string> window_kg, time_window;
    void add(CLI::App* cmd);
    // The window given (missing halves from the bench's default), or nullopt; throws
    // pipeline::BadInput naming a bad value.
    std::optional<analysis::WindowConfig> window() const;
};

// The trial filter's options (--grain, --d, --D, ...); with_status_and_excluded adds --status and
// --excluded.
void add_filter_options(CLI::App* cmd, pipeline::FilterArgs& f,
                        bool with_status_and_excluded = true);

// The pictures `simulate`, the demo and `liggghts import` store with a trial: the report's slices
// through the axis (report::slice_pictures), or none (--no-pictures).
pipeline::PictureMaker slice_picture_maker(bool no_pictures = false);
// Says on stderr that `what` has no pictures stored, and why, when `error` is not empty.
void warn_no_pictures(const std::string& what, const std::string& error);

// The `dem run` flags, also `simulate`'s (cmd_dem.cpp).
void add_dem_options(CLI::App* cmd, pipeline::DemArgs& a);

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
