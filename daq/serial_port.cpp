#include "daq/serial_port.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/file.h>
#include <sys/ioctl.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

#include "daq/asio.hpp"

#include <boost/asio/write.hpp>

namespace siloflux::daq {

namespace asio = boost::asio;

std::string SerialSettings::line_format() const {
    std::string s = format().to_string();
    if (flow == FlowControl::hardware) s += " RTS/CTS";
    if (flow == FlowControl::software) s += " XON/XOFF";
    return s;
}

void SerialSettings::validate() const {
    if (port.empty()) throw std::invalid_argument("serial port: no port given (--port)");
    static const unsigned rates[] = {300,   600,   1200,  2400,   4800,  9600,
                                     19200, 38400, 57600, 115200, 230400};
    bool ok = false;
    for (unsigned r : rates) ok = ok || r == baud;
    if (!ok)
        throw std::invalid_argument(fmt::format(
            "baud rate {} is not one of 300 600 1200 2400 4800 9600 19200 38400 57600 115200 "
            "230400",
            baud));
    if (data_bits < 5 || data_bits > 8)
        throw std::invalid_argument(fmt::format("data bits must be 5 to 8, not {}", data_bits));
    if (stop_bits != 1 && stop_bits != 2)
        throw std::invalid_argument(fmt::format("stop bits must be 1 or 2, not {}", stop_bits));
}

Parity parse_parity(const std::string& s) {
    if (s == "none" || s == "N" || s == "n") return Parity::none;
    if (s == "odd" || s == "O" || s == "o") return Parity::odd;
    if (s == "even" || s == "E" || s == "e") return Parity::even;
    throw std::invalid_argument(fmt::format("parity must be none, odd or even, not '{}'", s));
}

FlowControl parse_flow(const std::string& s) {
    if (s == "none") return FlowControl::none;
    if (s == "software" || s == "xonxoff") return FlowControl::software;
    if (s == "hardware" || s == "rtscts") return FlowControl::hardware;
    throw std::invalid_argument(
        fmt::format("flow control must be none, software or hardware, not '{}'", s));
}

PortInUse::PortInUse(const std::string& port, long holder, const std::string& cmd)
    : std::runtime_error(
          holder > 0
              ? fmt::format("{}: port in use by pid {} ({}): nothing was sent to it; stop that "
                            "program first, or choose another port",
                            port, holder, cmd.empty() ? "its command line is not readable" : cmd)
              : fmt::format("{}: port in use by another program (its lock is held): nothing was "
                            "sent to it",
                            port)),
      pid(holder),
      command(cmd) {}

PortHolder port_holder(const std::string& path) {
    struct stat st {};
    if (::stat(path.c_str(), &st) != 0) return {};
    // /proc/locks: "1: FLOCK  ADVISORY  WRITE 3506 00:19:4 0 EOF" (device in hex, inode).
    const std::string want =
        fmt::format("{:02x}:{:02x}:{}", major(st.st_dev), minor(st.st_dev), st.st_ino);
    std::ifstream locks("/proc/locks");
    std::string line;
    PortHolder h;
    while (std::getline(locks, line)) {
        std::istringstream r(line);
        std::string id, kind, mode, rw, dev;
        long pid = 0;
        if (!(r >> id >> kind)) continue;
        if (kind == "->") r >> kind;  // a waiter: "1: -> FLOCK ..."
        if (!(r >> mode >> rw >> pid >> dev)) continue;
        if (kind == "FLOCK" && dev == want) {
            h.pid = pid;
            break;
        }
    }
    if (h.pid > 0) {
        std::ifstream f(fmt::format("/proc/{}/cmdline", h.pid), std::ios::binary);
        std::string cmd((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
        while (!cmd.empty() && cmd.back() == '\0') cmd.pop_back();
        for (auto& c : cmd)
            if (c == '\0') c = ' ';
        h.command = cmd.substr(0, 200);
    }
    return h;
}

struct SerialPort::Impl {
    asio::io_context io;
    asio::serial_port port{io};
};

SerialPort::SerialPort(SerialSettings settings)
    : settings_(std::move(settings)), impl_(std::make_unique<Impl>()) {
    settings_.validate();
    // Opened by hand, not by Asio's open (which sets the line's options at once): a port that
    // is another process's must be left as it is, its settings too.
    const int fd = ::open(settings_.port.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
        const int err = errno;
        if (err == EBUSY) {  // TIOCEXCL of another process
            const auto h = port_holder(settings_.port);
            throw PortInUse(settings_.port, h.pid, h.command);
        }
        if (err == EISDIR)
            throw NotSerialPort(fmt::format(
                "{} is a folder, not a serial device: give the balance's port (see `siloflux "
                "ports`)",
                settings_.port));
        std::string hint;
        if (err == EACCES)
            hint =
                " (add yourself to the dialout group: sudo usermod -aG dialout $USER, then log "
                "in again)";
        else if (err == ENOENT)
            hint = " (no such device: see `siloflux ports`)";
        throw std::runtime_error(
            fmt::format("cannot open {}: {}{}", settings_.port, std::strerror(err), hint));
    }
    if (!::isatty(fd)) {  // a file or another device: its bytes are no balance's lines
        struct stat st {};
        const bool file = ::fstat(fd, &st) == 0 && S_ISREG(st.st_mode);
        ::close(fd);
        throw NotSerialPort(fmt::format(
            "{} is {}, not a serial device: give the balance's port, e.g. /dev/ttyUSB0 (see "
            "`siloflux ports`){}",
            settings_.port, file ? "a file" : "a device that is not a terminal",
            file ? "; to read a recorded file, use `siloflux import`" : ""));
    }
    if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
        const auto h = port_holder(settings_.port);
        // This process's own earlier descriptor (a reconnect to the same device while the old
        // one is still open) holds it already: that one is ours.
        if (h.pid != static_cast<long>(::getpid())) {
            ::close(fd);
            throw PortInUse(settings_.port, h.pid, h.command);
        }
    }
    ::ioctl(fd, TIOCEXCL);  // other openers get EBUSY (root is not stopped by it: the flock is)
    // A raw line, as Asio's open makes it: no echo, no line editing, no translation.
    termios t{};
    if (::tcgetattr(fd, &t) == 0) {
        ::cfmakeraw(&t);
        t.c_iflag |= IGNPAR;
        t.c_cflag |= CREAD | CLOCAL;
        ::tcsetattr(fd, TCSANOW, &t);
    }
    boost::system::error_code ec;
    impl_->port.assign(fd, ec);
    if (ec) {
        ::close(fd);
        throw std::runtime_error(fmt::format("cannot use {}: {}", settings_.port, ec.message()));
    }
    using sp = asio::serial_port_base;
    auto parity = settings_.parity == Parity::none  ? sp::parity::none
                  : settings_.parity == Parity::odd ? sp::parity::odd
                                                    : sp::parity::even;
    auto flow = settings_.flow == FlowControl::none       ? sp::flow_control::none
                : settings_.flow == FlowControl::software ? sp::flow_control::software
                                                          : sp::flow_control::hardware;
    auto stop = settings_.stop_bits == 2 ? sp::stop_bits::two : sp::stop_bits::one;
    try {
        impl_->port.set_option(sp::baud_rate(settings_.baud));
        impl_->port.set_option(sp::character_size(settings_.data_bits));
        impl_->port.set_option(sp::parity(parity));
        impl_->port.set_option(sp::stop_bits(stop));
        impl_->port.set_option(sp::flow_control(flow));
    } catch (const boost::system::system_error& e) {
        throw std::runtime_error(fmt::format("cannot configure {} as {}: {}", settings_.port,
                                             settings_.line_format(), e.code().message()));
    }
}

SerialPort::~SerialPort() {
    boost::system::error_code ignored;
    impl_->port.close(ignored);
}

std::size_t SerialPort::read_some(char* buf, std::size_t n, std::chrono::milliseconds timeout) {
    boost::system::error_code ec;
    std::size_t got = 0;
    bool done = false;
    impl_->port.async_read_some(asio::buffer(buf, n),
                                [&](const boost::system::error_code& e, std::size_t k) {
                                    ec = e;
                                    got = k;
                                    done = true;
                                });
    impl_->io.restart();
    impl_->io.run_for(timeout);
    if (!done) {
        boost::system::error_code ignored;
        impl_->port.cancel(ignored);
        impl_->io.restart();
        impl_->io.run();  // let the handler finish (operation_aborted, or data that just came)
    }
    if (ec == asio::error::operation_aborted) return got;
    if (ec == asio::error::eof)
        throw Disconnected(fmt::format("{} closed (end of file)", settings_.port));
    if (ec) throw Disconnected(fmt::format("reading {} failed: {}", settings_.port, ec.message()));
    return got;
}

void SerialPort::write(std::string_view bytes) {
    boost::system::error_code ec;
    asio::write(impl_->port, asio::buffer(bytes.data(), bytes.size()), ec);
    if (ec)
        throw Disconnected(fmt::format("writing to {} failed: {}", settings_.port, ec.message()));
}

void SerialPort::discard_input() { ::tcflush(impl_->port.native_handle(), TCIFLUSH); }

std::string SerialPort::describe() const {
    return fmt::format("{} at {}", settings_.port, settings_.line_format());
}

}  // namespace siloflux::daq
