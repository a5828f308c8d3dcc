#include "serve/http_server.hpp"

// Asio first, through the project's one wrapper (it includes <utility> before Boost 1.74's Asio).
#include "daq/asio.hpp"

#include <fmt/format.h>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <map>
#include <mutex>
#include <thread>
#include <vector>

namespace siloflux::serve::http {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace bhttp = boost::beast::http;
using tcp = asio::ip::tcp;

std::optional<std::string> percent_decode(const std::string& s, bool plus_is_space) {
    std::string out;
    out.reserve(s.size());
    auto hex = [](char c) -> int {
        if (c >= '0' && c <= '9') return c - '0';
        if (c >= 'a' && c <= 'f') return c - 'a' + 10;
        if (c >= 'A' && c <= 'F') return c - 'A' + 10;
        return -1;
    };
    for (std::size_t i = 0; i < s.size(); ++i) {
        char c = s[i];
        if (c == '%') {
            if (i + 2 >= s.size()) return std::nullopt;
            int h = hex(s[i + 1]), l = hex(s[i + 2]);
            if (h < 0 || l < 0) return std::nullopt;
            c = static_cast<char>(h * 16 + l);
            i += 2;
        } else if (c == '+' && plus_is_space) {
            c = ' ';
        }
        if (c == '\0') return std::nullopt;
        out += c;
    }
    return out;
}

bool same_secret(const std::string& a, const std::string& b) {
    // Every byte of the longer one looked at, whatever differs where.
    const std::size_t n = std::max(a.size(), b.size());
    unsigned diff = a.size() == b.size() ? 0U : 1U;
    for (std::size_t i = 0; i < n; ++i) {
        const auto x = static_cast<unsigned char>(i < a.size() ? a[i] : 0);
        const auto y = static_cast<unsigned char>(i < b.size() ? b[i] : 0);
        diff |= static_cast<unsigned>(x ^ y);
    }
    return diff == 0;
}

Response json_response(int status, const std::string& body) {
    return Response{status, "application/json", body};
}

Response error_response(int status, const std::string& message) {
    return json_response(status, nlohmann::json{{"error", message}}.dump());
}

namespace {

std::optional<Request> parse_target(const std::string& method, const std::string& target) {
    Request r;
    r.method = method;
    r.target = target;
    auto q = target.find('?');
    auto path = percent_decode(target.substr(0, q), false);
    if (!path) return std::nullopt;
    r.path = *path;
    if (q != std::string::npos) {
        std::string qs = target.substr(q + 1);
        std::size_t b = 0;
        while (b <= qs.size()) {
            auto e = qs.find('&', b);
            if (e == std::string::npos) e = qs.size();
            std::string kv = qs.substr(b, e - b);
            if (!kv.empty()) {
                auto eq = kv.find('=');
                auto k = percent_decode(kv.substr(0, eq), true);
                auto v = percent_decode(eq == std::string::npos ? "" : kv.substr(eq + 1), true);
                if (!k || !v) return std::nullopt;
                r.query[*k] = *v;
            }
            b = e + 1;
        }
    }
    return r;
}

}  // namespace

struct Server::Impl {
    ServerOptions options;
    std::function<std::unique_ptr<Handler>()> make_handler;
    // Before the io_context: the sessions it still holds when it is destroyed count themselves
    // out of these.
    std::atomic<int> connections{0};
    // Connections by client address (the sessions count themselves in and out).
    std::mutex clients_mutex;
    std::map<std::string, int> clients;
    asio::io_context ioc;
    tcp::acceptor acceptor{ioc};

    void accept();
};

namespace {

// The token a request carries: its bearer token, else its siloflux_token cookie.
std::string token_of(const bhttp::request<bhttp::string_body>& req) {
    const std::string auth(req[bhttp::field::authorization]);
    if (auth.rfind("Bearer ", 0) == 0) return auth.substr(7);
    const std::string cookies(req[bhttp::field::cookie]);
    std::size_t b = 0;
    while (b < cookies.size()) {
        auto e = cookies.find(';', b);
        if (e == std::string::npos) e = cookies.size();
        auto kv = cookies.substr(b, e - b);
        kv.erase(0, kv.find_first_not_of(' '));
        if (kv.rfind("siloflux_token=", 0) == 0) return kv.substr(15);
        b = e + 1;
    }
    return "";
}

class Session : public std::enable_shared_from_this<Session> {
  public:
    Session(tcp::socket socket, Server::Impl& server, std::unique_ptr<Handler> handler,
            std::string client)
        : stream_(std::move(socket)),
          timer_(stream_.get_executor()),
          server_(server),
          handler_(std::move(handler)),
          client_(std::move(client)) {
        ++server_.connections;
    }
    ~Session() {
        --server_.connections;
        std::lock_guard lock(server_.clients_mutex);
        if (--server_.clients[client_] <= 0) server_.clients.erase(client_);
    }

    void read() {
        parser_.emplace();
        parser_->header_limit(16 * 1024);
        parser_->body_limit(16 * 1024);
        stream_.expires_after(server_.options.read_timeout);
        bhttp::async_read(
            stream_, buffer_, *parser_,
            [self = shared_from_this()](beast::error_code ec, std::size_t) { self->on_read(ec); });
    }

  private:
    void on_read(beast::error_code ec) {
        if (ec) return close();  // end of stream, a timeout, a malformed request: nothing to answer
        auto req = parser_->release();
        keep_alive_ = req.keep_alive();
        Reply reply = Response{};
        const auto& o = server_.options;
        const std::size_t line = req.method_string().size() + req.target().size() + 10;
        if (line > o.max_request_line) {
            keep_alive_ = false;
            reply =
                error_response(414, fmt::format("the request line is {} bytes: at most {} are read",
                                                line, o.max_request_line));
        } else if (!o.token.empty() && !same_secret(token_of(req), o.token)) {
            // Without the token nothing is served, the page included; /?token=T sets it.
            auto r = parse_target("GET", std::string(req.target()));
            if (r && r->path == "/" && r->query.count("token") &&
                same_secret(r->query.at("token"), o.token)) {
                Response go{303, "text/plain", "the token is set: go to /\n"};
                go.location = "/";
                go.set_cookie = "siloflux_token=" + o.token +
                                "; Path=/; HttpOnly; SameSite=Strict; Max-Age=31536000";
                reply = go;
            } else {
                Response no = error_response(
                    401,
                    "this dashboard needs its access token: open the address `siloflux serve` "
                    "printed (http://HOST:PORT/?token=...), or send Authorization: Bearer TOKEN");
                no.www_authenticate = "Bearer realm=\"siloflux\"";
                reply = no;
            }
        } else if (req.method() != bhttp::verb::get && req.method() != bhttp::verb::head) {
            reply = error_response(
                405, fmt::format("{} is not served: the dashboard is read-only (GET and HEAD only)",
                                 std::string(req.method_string())));
        } else if (auto r = parse_target("GET", std::string(req.target())); !r) {
            reply = error_response(400, "a malformed percent escape in the address");
        } else {
            try {
                reply = handler_->handle(*r);
            } catch (const std::exception& e) {
                reply = error_response(500, e.what());
            }
        }
        // HEAD: the headers GET would send, no body (a stream's too: its headers only).
        head_ = req.method() == bhttp::verb::head;
        if (auto* stream = std::get_if<EventStream>(&reply)) {
            if (!head_) return start_events(std::move(*stream), req.version());
            reply = Response{200, "text/event-stream", "", "no-store"};
        }
        send(std::get<Response>(std::move(reply)), req.version());
    }

    // GET's answer, or HEAD's: the same status and headers, its length, no body.
    void send(Response r, unsigned version) {
        if (head_) {
            bhttp::response<bhttp::empty_body> res(static_cast<bhttp::status>(r.status), version);
            res.content_length(r.body.size());
            return write(std::move(res), r);
        }
        bhttp::response<bhttp::string_body> res(static_cast<bhttp::status>(r.status), version);
        res.body() = r.body;
        res.prepare_payload();
        write(std::move(res), r);
    }

    template <class Body>
    void write(bhttp::response<Body> response, const Response& r) {
        auto res = std::make_shared<bhttp::response<Body>>(std::move(response));
        res->set(bhttp::field::server, "siloflux");
        res->set(bhttp::field::content_type, r.content_type);
        res->set(bhttp::field::cache_control, r.cache_control);
        res->set("X-Content-Type-Options", "nosniff");
        if (r.status == 405) res->set(bhttp::field::allow, "GET, HEAD");
        if (!r.location.empty()) res->set(bhttp::field::location, r.location);
        if (!r.set_cookie.empty()) res->set(bhttp::field::set_cookie, r.set_cookie);
        if (!r.www_authenticate.empty())
            res->set(bhttp::field::www_authenticate, r.www_authenticate);
        res->keep_alive(keep_alive_);
        stream_.expires_after(server_.options.write_timeout);
        bhttp::async_write(stream_, *res,
                           [self = shared_from_this(), res](beast::error_code ec, std::size_t) {
                               if (ec || !self->keep_alive_) return self->close();
                               self->read();
                           });
    }

    void start_events(EventStream es, unsigned version) {
        events_ = std::move(es);
        header_ = fmt::format(
            "HTTP/{}.{} 200 OK\r\nServer: siloflux\r\nContent-Type: "
            "text/event-stream\r\nCache-Control: no-store\r\n"
            "X-Content-Type-Options: nosniff\r\nConnection: close\r\n\r\nretry: 1000\n\n",
            version / 10, version % 10);
        write_text(header_);
    }

    void write_text(const std::string& text) {
        stream_.expires_after(server_.options.write_timeout);
        asio::async_write(
            stream_, asio::buffer(text),
            [self = shared_from_this()](beast::error_code ec, std::size_t) {
                if (ec || self->last_)
                    return self
                        ->close();  // a vanished or stuck client ends only its own connection
                self->wait();
            });
    }

    void wait() {
        timer_.expires_after(events_.interval);
        timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
            if (ec) return;
            self->tick();
        });
    }

    void tick() {
        std::optional<std::string> next;
        try {
            next = events_.next();
        } catch (const std::exception& e) {
            next = fmt::format("event: error\ndata: {}\n\n",
                               nlohmann::json{{"error", e.what()}}.dump());
            last_ = true;  // the stream ends after this event
        }
        if (!next) return close();
        auto now = std::chrono::steady_clock::now();
        if (next->empty()) {
            // A comment now and then: a client that has gone is noticed by the failed write.
            if (now - last_write_ < std::chrono::seconds(10)) return wait();
            *next = ": keep-alive\n\n";
        }
        last_write_ = now;
        pending_ = std::move(*next);
        write_text(pending_);
    }

    void close() {
        timer_.cancel();
        beast::error_code ec;
        stream_.socket().shutdown(tcp::socket::shutdown_both, ec);
        stream_.close();
    }

    beast::tcp_stream stream_;
    asio::steady_timer timer_;
    beast::flat_buffer buffer_;
    std::optional<bhttp::request_parser<bhttp::string_body>> parser_;
    Server::Impl& server_;
    std::unique_ptr<Handler> handler_;
    bool keep_alive_ = false, last_ = false, head_ = false;
    std::string client_;
    EventStream events_;
    std::string header_, pending_;
    std::chrono::steady_clock::time_point last_write_ = std::chrono::steady_clock::now();
};

}  // namespace

void Server::Impl::accept() {
    acceptor.async_accept(asio::make_strand(ioc), [this](beast::error_code ec, tcp::socket socket) {
        if (ec == asio::error::operation_aborted) return;
        if (!ec) {
            bool overloaded = connections.load() >= options.max_connections;
            // One client (an address) holds at most its share: many idle or streaming
            // connections of one do not lock the others out.
            std::string client;
            beast::error_code e2;
            const auto remote = socket.remote_endpoint(e2);
            if (!e2) client = remote.address().to_string();
            {
                std::lock_guard lock(clients_mutex);
                if (++clients[client] > options.max_connections_per_client) overloaded = true;
            }
            std::unique_ptr<Handler> h;
            if (!overloaded) {
                try {
                    h = make_handler();
                } catch (const std::exception&) {
                    overloaded = true;  // answered 503 rather than dropped
                }
            }
            if (overloaded) {
                // Answered at once and closed: a connection over the limits holds no slot
                // while it waits to send its request (an idle one would until its timeout).
                {
                    std::lock_guard lock(clients_mutex);
                    if (--clients[client] <= 0) clients.erase(client);
                }
                static const std::string busy = [] {
                    const std::string body = nlohmann::json{
                        {"error",
                         "too many connections (from this client, or in all); "
                         "try again"}}.dump();
                    return fmt::format(
                        "HTTP/1.1 503 Service Unavailable\r\nServer: siloflux\r\nContent-Type: "
                        "application/json\r\nContent-Length: {}\r\nRetry-After: 1\r\n"
                        "Connection: close\r\n\r\n{}",
                        body.size(), body);
                }();
                beast::error_code e3;
                socket.non_blocking(true, e3);
                asio::write(socket, asio::buffer(busy), e3);  // (a few bytes: the kernel's buffer)
                socket.shutdown(tcp::socket::shutdown_both, e3);
                socket.close(e3);
            } else {
                std::make_shared<Session>(std::move(socket), *this, std::move(h), std::move(client))
                    ->read();
            }
        }
        accept();
    });
}

Server::Server(const ServerOptions& options, std::function<std::unique_ptr<Handler>()> make_handler)
    : impl_(std::make_unique<Impl>()) {
    impl_->options = options;
    impl_->make_handler = std::move(make_handler);
    beast::error_code ec;
    auto address = asio::ip::make_address(options.host, ec);
    if (ec) {  // a name (localhost, the machine's own): its first address, IPv4 before IPv6
        tcp::resolver resolver(impl_->ioc);
        auto found = resolver.resolve(options.host, "", ec);
        if (ec || found.empty())
            throw std::invalid_argument(
                fmt::format("'{}' is neither an IP address nor a name this machine resolves{}",
                            options.host, ec ? fmt::format(" ({})", ec.message()) : std::string()));
        address = found.begin()->endpoint().address();
        for (const auto& e : found)
            if (e.endpoint().address().is_v4()) {
                address = e.endpoint().address();
                break;
            }
    }
    tcp::endpoint ep(address, options.port);
    auto fail = [&](const char* what) {
        throw std::runtime_error(
            fmt::format("cannot {} {}:{}: {}", what, options.host, options.port, ec.message()));
    };
    impl_->acceptor.open(ep.protocol(), ec);
    if (ec) fail("open");
    impl_->acceptor.set_option(asio::socket_base::reuse_address(true), ec);
    impl_->acceptor.bind(ep, ec);
    if (ec) fail("listen on");
    impl_->acceptor.listen(asio::socket_base::max_listen_connections, ec);
    if (ec) fail("listen on");
    impl_->accept();
}

Server::~Server() { stop(); }

unsigned short Server::port() const { return impl_->acceptor.local_endpoint().port(); }

void Server::run() {
    std::vector<std::thread> extra;
    for (int i = 1; i < impl_->options.threads; ++i)
        extra.emplace_back([this] { impl_->ioc.run(); });
    impl_->ioc.run();
    for (auto& t : extra) t.join();
}

void Server::stop() { impl_->ioc.stop(); }

}  // namespace siloflux::serve::http
