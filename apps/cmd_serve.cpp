// `siloflux serve`: the dashboard (serve/api.hpp) on HOST:PORT until Ctrl-C or SIGTERM.
#include <fmt/format.h>
#include <CLI/CLI.hpp>

#include <charconv>
#include <chrono>
#include <filesystem>
#include <memory>
#include <optional>
#include <thread>

#include "apps/cli.hpp"
#include "serve/access.hpp"
#include "serve/api.hpp"
#include "serve/http_server.hpp"

namespace siloflux::app {

namespace {

namespace fs = std::filesystem;
namespace http = serve::http;

struct ServeArgs {
    std::string db, listen = "127.0.0.1:8080", assets, token_file;
    int threads = 2;
    double poll_s = 0.2;
};

int run_serve(const ServeArgs& a) {
    auto colon = a.listen.rfind(':');
    if (colon == std::string::npos || colon == 0)
        throw UsageError(
            fmt::format("--listen must be HOST:PORT (e.g. 127.0.0.1:8080), not '{}'", a.listen));
    std::string host = a.listen.substr(0, colon), port_text = a.listen.substr(colon + 1);
    if (host.size() > 2 && host.front() == '[' && host.back() == ']')
        host = host.substr(1, host.size() - 2);
    unsigned port = 0;
    auto [p, ec] = std::from_chars(port_text.data(), port_text.data() + port_text.size(), port);
    if (port_text.empty() || ec != std::errc{} || p != port_text.data() + port_text.size() ||
        port > 65535)
        throw UsageError(fmt::format("--listen: the port must be 0 to 65535, not '{}'", port_text));
    if (a.threads < 1 || a.threads > 64)
        throw UsageError(fmt::format("--threads must be 1 to 64, not {}", a.threads));
    if (!(a.poll_s >= 0.01 && a.poll_s <= 5))
        throw UsageError(fmt::format("--poll must be 0.01 to 5 s, not {}", a.poll_s));
    { auto check = open_for_reading(a.db); }  // a bad file is named now, not per request
    serve::Assets assets(a.assets.empty() ? serve::default_assets_dir() : fs::path(a.assets));
    http::ServerOptions o;
    o.host = host;
    o.port = static_cast<unsigned short>(port);
    o.threads = a.threads;
    // Anywhere but this machine's loopback the dashboard needs its token: the lab's network is
    // not the building's only visitor.
    const bool loopback = host == "127.0.0.1" || host == "::1" || host == "localhost";
    std::optional<serve::AccessToken> token;
    try {
        if (!a.token_file.empty())
            token = serve::read_token_file(a.token_file);
        else if (!loopback)
            token = serve::default_token(serve::default_token_path());
    } catch (const std::invalid_argument& e) {
        throw UsageError(e.what());
    }
    if (token) o.token = token->token;
    const auto poll = std::chrono::milliseconds(static_cast<int>(a.poll_s * 1000));
    std::unique_ptr<http::Server> server;
    try {
        server =
            std::make_unique<http::Server>(o, [&] { return serve::make_api(a.db, assets, poll); });
    } catch (const std::invalid_argument& e) {
        throw UsageError(fmt::format("--listen: {}", e.what()));
    }
    // Ctrl-C or SIGTERM stops the server: a watcher thread polls the CLI's interrupted flag.
    // (Installed before the address is printed: whoever reads it may stop the server at once.)
    install_signal_handlers();
    const std::string where =
        fmt::format("http://{}:{}/", host.find(':') != std::string::npos ? "[" + host + "]" : host,
                    server->port());
    fmt::print("serving {} read-only on {} ({} files from {}){}\n", a.db, where, assets.size(),
               assets.dir(),
               loopback ? ""
                        : "; NOTE: reachable from other machines, with the token, without TLS "
                          "(docs/dashboard.md)");
    if (token)
        fmt::print("access token {} in {}; open once, in each browser: {}?token={}\n",
                   token->made ? "made" : "read", token->file, where, token->token);
    std::fflush(stdout);
    std::thread watcher([&] {
        while (!interrupted.load()) std::this_thread::sleep_for(std::chrono::milliseconds(100));
        server->stop();
    });
    server->run();
    interrupted = true;
    watcher.join();
    return exit_ok;
}

}  // namespace

void register_serve_command(CLI::App& app, Action& action) {
    auto a = std::make_shared<ServeArgs>();
    auto* c = app.add_subcommand(
        "serve", "the dashboard: browse trials and campaigns, watch a trial live (read-only)");
    add_db_option(c, a->db);
    c->add_option("--listen", a->listen, "HOST:PORT to listen on (0 as the port: any free one)")
        ->capture_default_str();
    c->add_option("--token-file", a->token_file,
                  "the access token every request must carry (a file of the owner's only, its "
                  "first line); without it, an address other than loopback gets a token made "
                  "once into ~/.config/siloflux/serve-token");
    c->add_option("--assets", a->assets,
                  "the front end's folder (default: share/siloflux/web beside the binary)");
    c->add_option("--threads", a->threads, "threads serving connections")->capture_default_str();
    c->add_option("--poll", a->poll_s, "seconds between looks for new samples of a live trial")
        ->capture_default_str();
    c->callback([a, &action] { action = [a] { return run_serve(*a); }; });
}

}  // namespace siloflux::app
