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
    master_ = UniqueFd(::posix_openpt(O_RDWR | O_NOCTTY));
    if (!master_.valid())
        throw std::runtime_error(
            fmt::format("cannot open a pseudo-terminal: {}", std::strerror(errno)));
    if (::grantpt(master_.get()) != 0 || ::unlockpt(master_.get()) != 0)
        throw std::runtime_error(
            fmt::format("cannot unlock the pseudo-terminal: {}", std::strerror(errno)));
    char name[128];
    if (::ptsname_r(master_.get(), name, sizeof name) != 0)
        throw std::runtime_error(
            fmt::format("cannot name the pseudo-terminal: {}", std::strerror(errno)));
    path_ = name;
    held_slave_ = UniqueFd(::open(name, O_RDWR | O_NOCTTY));
    if (!held_slave_.valid())
        throw std::runtime_error(fmt::format("cannot open {}: {}", path_, std::strerror(errno)));
    termios tio{};
    ::tcgetattr(held_slave_.get(), &tio);
    ::cfmakeraw(&tio);
    ::cfsetispeed(&tio, B9600);
    ::cfsetospeed(&tio, B9600);
    ::tcsetattr(held_slave_.get(), TCSANOW, &tio);
    int flags = ::fcntl(master_.get(), F_GETFL);
    ::fcntl(master_.get(), F_SETFL, flags | O_NONBLOCK);
}

}  // namespace siloflux::daq
