// A small HTTP/1.1 server on Boost.Beast for `siloflux serve`: GET only, one handler object per
// connection (it owns that connection's database handle), plain responses or a server-sent-events
// stream. Every socket operation has a deadline, so a slow or vanished client only ever holds
// its own connection.
#pragma once

#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <variant>

namespace siloflux::serve::http {

struct Request {
    std::string method, target, path;          // target = path?query; path percent-decoded
    std::map<std::string, std::string> query;  // decoded; a repeated key keeps the last value
};

struct Response {
    int status = 200;
    std::string content_type = "application/json";
    std::string body;
    std::string cache_control = "no-store";
    std::string location{}, set_cookie{}, www_authenticate{};  // sent when set
};

// A server-sent-events stream: `next` is called every `interval` and returns the text to send
// (complete "event:/data:" blocks, or "" for nothing this time), or nullopt to end the stream.
struct EventStream {
    std::function<std::optional<std::string>()> next;
    std::chrono::milliseconds interval{250};
};

using Reply = std::variant<Response, EventStream>;

// One per connection, made when it is accepted; its calls never overlap.
class Handler {
  public:
    virtual ~Handler() = default;
    virtual Reply handle(const Request& request) = 0;
};

struct ServerOptions {
    std::string host = "127.0.0.1";
    unsigned short port = 8080;  // 0: any free port
    int threads = 2;
    int max_connections = 64;             // beyond: 503
    int max_connections_per_client = 16;  // from one address; beyond: 503
    std::size_t max_request_line = 8192;  // a longer method + target + version: 414
    std::chrono::seconds read_timeout{30}, write_timeout{10};
    // When set, every request needs it (401 otherwise, the page included): as
    // "Authorization: Bearer TOKEN", or the cookie siloflux_token, which GET /?token=TOKEN sets
    // (and redirects to /). Compared in constant time.
    std::string token;
};

// Whether a and b are equal, in a time that depends on their lengths only.
bool same_secret(const std::string& a, const std::string& b);

class Server {
  public:
    // Binds and listens. Throws std::invalid_argument for a host that is not an IP address,
    // std::runtime_error naming the address when it cannot listen (in use, not this machine's).
    Server(const ServerOptions& options, std::function<std::unique_ptr<Handler>()> make_handler);
    ~Server();
    Server(const Server&) = delete;
    Server& operator=(const Server&) = delete;
    unsigned short port() const;  // the bound port (useful with port 0)
    // Serves until `stop()` (callable from any thread or a signal-watching loop).
    void run();
    void stop();

    struct Impl;  // opaque: defined in http_server.cpp

  private:
    std::unique_ptr<Impl> impl_;
};

// Helpers for handlers.
Response json_response(int status, const std::string& body);
Response error_response(int status, const std::string& message);  // {"error": message}
// nullopt for a malformed escape ("%zz", a cut "%4") or a decoded NUL.
std::optional<std::string> percent_decode(const std::string& s, bool plus_is_space);

}  // namespace siloflux::serve::http
