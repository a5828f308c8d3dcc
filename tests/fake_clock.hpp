// A wall clock the test steps: libfaketime (Debian's faketime, installed by scripts/setup.sh
// test) preloaded into the programs a test runs, reading its offset from a file at every call.
// The monotonic clock is left alone, as a real clock step leaves it.
#pragma once

#include <filesystem>
#include <fstream>
#include <optional>
#include <string>
#include <vector>

namespace siloflux::test {

class FakeClock {
  public:
    static constexpr const char* library = "/usr/lib/x86_64-linux-gnu/faketime/libfaketime.so.1";

    // Why libfaketime cannot be used here, if it cannot: a test then skips, saying so
    // (`if (auto why = FakeClock::unavailable()) SILOFLUX_SKIP(*why);`).
    static std::optional<std::string> unavailable() {
        if (!std::filesystem::exists(library))
            return "libfaketime is not installed (apt install faketime)";
#ifdef SILOFLUX_SANITIZED_BINARY
        return "the sanitized siloflux cannot take libfaketime by LD_PRELOAD (the sanitizer's "
               "runtime must come first); the release build runs this test";
#else
        return std::nullopt;
#endif
    }
    // The offset file in `dir`, at +0.
    explicit FakeClock(const std::string& dir) : offset_(dir + "/clock-offset") { set("+0"); }
    // "-1h", "+0": the clock the programs see from now on.
    void set(const char* offset) const {
        std::ofstream f(offset_ + ".new");
        f << offset << "\n";
        f.close();
        std::filesystem::rename(offset_ + ".new", offset_);  // whole: it is read at any moment
    }
    // `argv` run under this clock.
    std::vector<std::string> run(const std::vector<std::string>& argv) const {
        std::vector<std::string> all = {"/usr/bin/env", std::string("LD_PRELOAD=") + library,
                                        "FAKETIME_TIMESTAMP_FILE=" + offset_, "FAKETIME_NO_CACHE=1",
                                        "FAKETIME_DONT_FAKE_MONOTONIC=1"};
        all.insert(all.end(), argv.begin(), argv.end());
        return all;
    }

  private:
    std::string offset_;
};

}  // namespace siloflux::test
