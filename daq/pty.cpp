#include "daq/pty.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <stdexcept>

namespace siloflux::daq {

PseudoTerminal::PseudoTerminal() {
    master_ = ::posix_openpt(O_RDWR | O_NOCTTY);
    if (master_ < 0)
        throw std::runtime_error(
            fmt::format("cannot open a pseudo-terminal: {}", std::strerror(errno)));
    if (::grantpt(master_) != 0 || ::unlockpt(master_) != 0) {
        int e = errno;
        ::close(master_);
        throw std::runtime_error(
            fmt::format("cannot unlock the pseudo-terminal: {}", std::strerror(e)));
    }
    char name[128];
    if (::ptsname_r(master_, name, sizeof name) != 0) {
        int e = errno;
        ::close(master_);
        throw std::runtime_error(
            fmt::format("cannot name the pseudo-terminal: {}", std::strerror(e)));
    }
    path_ = name;
    held_slave_ = ::open(name, O_RDWR | O_NOCTTY);
    if (held_slave_ < 0) {
        int e = errno;
        ::close(master_);
        throw std::runtime_error(fmt::format("cannot open {}: {}", path_, std::strerror(e)));
    }
    termios tio{};
    ::tcgetattr(held_slave_, &tio);
    ::cfmakeraw(&tio);
    ::cfsetispeed(&tio, B9600);
    ::cfsetospeed(&tio, B9600);
    ::tcsetattr(held_slave_, TCSANOW, &tio);
    int flags = ::fcntl(master_, F_GETFL);
    ::fcntl(master_, F_SETFL, flags | O_NONBLOCK);
}

PseudoTerminal::~PseudoTerminal() {
    if (held_slave_ >= 0) ::close(held_slave_);
    if (master_ >= 0) ::close(master_);
}

}  // namespace siloflux::daq
