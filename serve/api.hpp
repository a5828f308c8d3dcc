// The dashboard's HTTP handler: a read-only JSON API over the trial database, a stream of a
// recording trial's new samples (server-sent events, following the WAL database), and the front
// end's files (web/, built by scripts/setup.sh). docs/dashboard.md describes the API.
#pragma once

#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>

#include "core/errors.hpp"
#include "serve/http_server.hpp"

namespace siloflux::serve {

// The front end's folder cannot be served (no index.html), naming it.
class NoAssets : public InputError {
  public:
    using InputError::InputError;
};

// ---- the front end's files --------------------------------------------------------------------

// Read once at start: a request can only ever name one of these, never a path on disk.
class Assets {
  public:
    explicit Assets(const std::filesystem::path& dir) {
        std::error_code ec;
        if (!std::filesystem::is_directory(dir, ec) ||
            !std::filesystem::exists(dir / "index.html", ec))
            throw NoAssets("no dashboard files in " + dir.string() +
                           " (index.html missing): run scripts/setup.sh and build, or give "
                           "--assets DIR");
        for (auto it = std::filesystem::recursive_directory_iterator(dir, ec);
             it != std::filesystem::recursive_directory_iterator(); it.increment(ec)) {
            if (ec) break;
            if (!it->is_regular_file()) continue;
            auto rel = std::filesystem::relative(it->path(), dir).generic_string();
            std::ifstream f(it->path(), std::ios::binary);
            std::ostringstream s;
            s << f.rdbuf();
            files_["/" + rel] = s.str();
        }
        dir_ = dir.string();
    }
    const std::string* find(const std::string& path) const {
        auto it = files_.find(path == "/" ? "/index.html" : path);
        return it == files_.end() ? nullptr : &it->second;
    }
    const std::string& dir() const { return dir_; }
    std::size_t size() const { return files_.size(); }

    static std::string content_type(const std::string& path) {
        static const std::map<std::string, std::string> types = {
            {".html", "text/html; charset=utf-8"},
            {".js", "text/javascript; charset=utf-8"},
            {".mjs", "text/javascript; charset=utf-8"},
            {".css", "text/css; charset=utf-8"},
            {".svg", "image/svg+xml"},
            {".png", "image/png"},
            {".json", "application/json"},
            {".ico", "image/x-icon"},
            {".txt", "text/plain; charset=utf-8"}};
        auto ext = std::filesystem::path(path == "/" ? "/index.html" : path).extension().string();
        auto it = types.find(ext);
        return it == types.end() ? "application/octet-stream" : it->second;
    }

  private:
    std::map<std::string, std::string> files_;
    std::string dir_;
};

// Beside the binary: build/bin/siloflux -> build/share/siloflux/web.
std::filesystem::path default_assets_dir();

// One handler per connection (the server makes one for each): each opens the database
// read-only on its first request.
std::unique_ptr<http::Handler> make_api(std::string db_path, const Assets& assets,
                                        std::chrono::milliseconds poll);

}  // namespace siloflux::serve
