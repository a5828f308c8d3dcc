// The dashboard's HTTP handler: a read-only JSON API over the trial database, a stream of a
// recording trial's new samples (server-sent events, following the WAL database), and the front
// end's files (web/, built by scripts/setup.sh). docs/dashboard.md describes the API.
#pragma once

#include <chrono>
#include <filesystem>
#include <map>
#include <memory>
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
    // Reads every file below `dir`; throws NoAssets when it holds no index.html.
    explicit Assets(const std::filesystem::path& dir);
    // The file at a request's path ("/" is index.html), or nullptr.
    const std::string* find(const std::string& path) const;
    const std::string& dir() const { return dir_; }
    std::size_t size() const { return files_.size(); }

    // The Content-Type of a path by its extension (application/octet-stream otherwise).
    static std::string content_type(const std::string& path);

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
