// The CLI's shared pieces: the signal flag, --db, the recorded command line, "a,b" pairs.
#include <fmt/format.h>

#include <csignal>

#include "apps/cli.hpp"
#include "db/database.hpp"

namespace siloflux::app {

std::atomic<bool> interrupted{false};
std::string command_line;

namespace {
extern "C" void on_signal(int) { interrupted.store(true); }
}  // namespace

void install_signal_handlers() {
    struct sigaction sa {};
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, nullptr);
    sigaction(SIGTERM, &sa, nullptr);
}

void add_db_option(CLI::App* cmd, std::string& path) {
    path = db::default_database_path();
    cmd->add_option("--db", path, "the trial database (SQLite file)")
        ->capture_default_str()
        ->envname("SILOFLUX_DB");
}

std::pair<double, double> parse_pair(const std::string& text, const std::string& what) {
    auto comma = text.find(',');
    try {
        if (comma == std::string::npos) throw std::invalid_argument("no comma");
        std::size_t a = 0, b = 0;
        double x = std::stod(text.substr(0, comma), &a);
        double y = std::stod(text.substr(comma + 1), &b);
        if (a != comma || b != text.size() - comma - 1) throw std::invalid_argument("trailing");
        return {x, y};
    } catch (const std::exception&) {
        throw UsageError(
            fmt::format("{} takes two numbers separated by a comma, like 0.5,2; "
                        "not '{}'",
                        what, text));
    }
}

}  // namespace siloflux::app
