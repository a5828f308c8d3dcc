#include "pipeline/terminal.hpp"

#include <fmt/format.h>
#include <poll.h>
#include <termios.h>
#include <unistd.h>

#include <cstdio>

namespace siloflux::pipeline {

struct KeyReader::Saved {
    termios tio{};
};

KeyReader::KeyReader() {
    if (!::isatty(STDIN_FILENO)) return;
    termios before{};
    if (::tcgetattr(STDIN_FILENO, &before) != 0) return;
    saved_ = std::make_unique<Saved>(Saved{before});
    termios raw = before;
    raw.c_lflag &= ~static_cast<tcflag_t>(ICANON | ECHO);
    raw.c_cc[VMIN] = 0;
    raw.c_cc[VTIME] = 0;
    active_ = ::tcsetattr(STDIN_FILENO, TCSANOW, &raw) == 0;
}

KeyReader::~KeyReader() {
    if (saved_) ::tcsetattr(STDIN_FILENO, TCSANOW, &saved_->tio);
}

std::optional<char> KeyReader::poll_key() {
    if (!active_) return std::nullopt;
    pollfd p{STDIN_FILENO, POLLIN, 0};
    if (::poll(&p, 1, 0) <= 0) return std::nullopt;
    char c = 0;
    if (::read(STDIN_FILENO, &c, 1) != 1) return std::nullopt;
    return c;
}

LiveLine::LiveLine(bool enabled, double plain_every_s)
    : enabled_(enabled), tty_(::isatty(STDERR_FILENO) != 0), plain_every_s_(plain_every_s) {}

void LiveLine::show(double elapsed_s, const std::string& text) {
    if (!enabled_) return;
    if (tty_) {
        fmt::print(stderr, "\r\033[K{}", text);
        std::fflush(stderr);
        drawn_ = true;
    } else if (elapsed_s - last_plain_ >= plain_every_s_) {
        fmt::print(stderr, "{}\n", text);
        last_plain_ = elapsed_s;
    }
}

void LiveLine::finish() {
    if (enabled_ && tty_ && drawn_) fmt::print(stderr, "\n");
    drawn_ = false;
}

}  // namespace siloflux::pipeline
