// A serial port (RS-232, an FTDI virtual COM port, or a pseudo-terminal) as a ByteStream.
#pragma once

#include <memory>
#include <string>

#include "core/errors.hpp"
#include "daq/byte_stream.hpp"
#include "daq/uart.hpp"

namespace siloflux::daq {

enum class FlowControl { none, software, hardware };

struct SerialSettings {
    std::string port;  // /dev/ttyUSB0, /dev/serial/by-id/..., /dev/pts/N
    unsigned baud = 9600;
    unsigned data_bits = 8;  // 5..8
    Parity parity = Parity::none;
    unsigned stop_bits = 1;  // 1 or 2
    FlowControl flow = FlowControl::none;

    // "9600 8N1" (plus " RTS/CTS" or " XON/XOFF" when flow control is on).
    std::string line_format() const;
    LineFormat format() const { return {baud, data_bits, parity, stop_bits}; }
    void set_format(const LineFormat& f) {
        baud = f.baud;
        data_bits = f.data_bits;
        parity = f.parity;
        stop_bits = f.stop_bits;
    }
    // Throws std::invalid_argument naming the bad field.
    void validate() const;
};

Parity parse_parity(const std::string& s);     // none|odd|even (or N|O|E); throws
FlowControl parse_flow(const std::string& s);  // none|software|hardware (xonxoff|rtscts)

// The port is another program's: it holds the port's lock (another siloflux acquire or probe,
// or any program that locks a serial device as siloflux does). Nothing was sent to it and its
// settings were not touched. `pid` 0: the holder could not be found.
class PortInUse : public std::runtime_error {
  public:
    PortInUse(const std::string& port, long pid, const std::string& command);
    long pid;
    std::string command;  // the holder's command line, if it could be read
};

// The path is not a serial device (a file, a folder, /dev/null): a mistyped --port, not a fault
// of the line. Nothing was written to it.
class NotSerialPort : public InputError {
  public:
    using InputError::InputError;
};

// Who holds the lock of the device at `path` (/proc/locks), and their command line; pid 0 when
// no process is found.
struct PortHolder {
    long pid = 0;
    std::string command;
};
PortHolder port_holder(const std::string& path);

class SerialPort final : public ByteStream {
  public:
    // Opens the port for this process alone (TIOCEXCL, and an advisory flock that every
    // siloflux takes, root's too), then configures it. Throws PortInUse when another process
    // holds it (before anything is sent or set), std::runtime_error with the port, the reason
    // and, for "permission denied", how to fix it.
    explicit SerialPort(SerialSettings settings);
    ~SerialPort() override;
    SerialPort(const SerialPort&) = delete;
    SerialPort& operator=(const SerialPort&) = delete;

    std::size_t read_some(char* buf, std::size_t n, std::chrono::milliseconds timeout) override;
    void write(std::string_view bytes) override;
    void discard_input() override;
    std::string describe() const override;
    const SerialSettings& settings() const { return settings_; }

  private:
    struct Impl;
    SerialSettings settings_;
    std::unique_ptr<Impl> impl_;
};

}  // namespace siloflux::daq
