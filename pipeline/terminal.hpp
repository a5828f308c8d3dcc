// The operator's terminal during a trial: single keys without Enter, and one live status line.
#pragma once

#include <memory>
#include <optional>
#include <string>

namespace siloflux::pipeline {

// While alive, a terminal on stdin delivers keys one by one (no echo, no Enter). Ctrl-C still
// raises SIGINT. Restores the terminal in its destructor. Inactive when stdin is not a terminal.
class KeyReader {
  public:
    KeyReader();
    ~KeyReader();
    KeyReader(const KeyReader&) = delete;
    KeyReader& operator=(const KeyReader&) = delete;
    bool active() const { return active_; }
    // A key pressed since the last call, if any. Never blocks.
    std::optional<char> poll_key();

  private:
    bool active_ = false;
    struct Saved;  // the terminal's settings before, put back on destruction
    std::unique_ptr<Saved> saved_;
};

// One status line on stderr, redrawn in place when stderr is a terminal; otherwise printed as a
// plain line at most every `plain_every_s` seconds.
class LiveLine {
  public:
    explicit LiveLine(bool enabled, double plain_every_s = 10.0);
    void show(double elapsed_s, const std::string& text);
    void finish();  // ends the line
  private:
    bool enabled_, tty_;
    double plain_every_s_, last_plain_ = -1e9;
    bool drawn_ = false;
};

}  // namespace siloflux::pipeline
