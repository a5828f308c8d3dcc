// Running the siloflux binary from tests: to completion, or in the background.
#pragma once

#include <sys/types.h>

#include <chrono>
#include <string>
#include <vector>

namespace siloflux::test {

struct Result {
    int exit_code = -1;  // -1: killed by a signal or timed out
    std::string out, err;
};

// Runs argv[0] with arguments, stdin from /dev/null, and waits (killing it after `timeout`).
Result run(const std::vector<std::string>& argv,
           std::chrono::seconds timeout = std::chrono::seconds(120));

// A process in the background whose stdout can be read line by line.
class Background {
  public:
    explicit Background(const std::vector<std::string>& argv);
    ~Background();  // SIGTERM, then SIGKILL after 2 s
    Background(const Background&) = delete;
    Background& operator=(const Background&) = delete;
    // The first line it prints (waits up to `timeout`); throws on timeout or exit.
    std::string first_line(std::chrono::seconds timeout = std::chrono::seconds(10));
    // The next line it prints, taken (the first call gives the first line; first_line() does not
    // take it); throws as first_line does.
    std::string next_line(std::chrono::seconds timeout = std::chrono::seconds(10));
    pid_t pid() const { return pid_; }
    int terminate();  // SIGTERM and wait; returns the exit code
    // Waits for it to end by itself; its exit code (-1: it did not within `timeout`, and was
    // ended).
    int wait(std::chrono::seconds timeout = std::chrono::seconds(60));

  private:
    pid_t pid_ = -1;
    int out_fd_ = -1;
    std::string buf_;
};

std::string bin();       // path of the siloflux binary under test
std::string temp_dir();  // a fresh folder under /tmp

// A fresh folder under /tmp, removed with everything in it when the test ends (a failing
// REQUIRE too).
class TempDir {
  public:
    TempDir() : path_(temp_dir()) {}
    ~TempDir();
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;
    const std::string& path() const { return path_; }
    std::string file(const std::string& name) const { return path_ + "/" + name; }

  private:
    std::string path_;
};

}  // namespace siloflux::test
