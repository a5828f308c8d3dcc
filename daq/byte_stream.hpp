// The transport under the OHAUS driver: a serial port, a pseudo-terminal (also a serial port to
// us) or an in-memory stream. The driver never knows which.
#pragma once

#include <chrono>
#include <cstddef>
#include <stdexcept>
#include <string>
#include <string_view>
#include <thread>

namespace siloflux::daq {

using Clock = std::chrono::steady_clock;

// The device went away: EOF (a closed pseudo-terminal), EIO/ENODEV (a pulled USB adapter), or a
// failed write. All of them mean the same to the driver.
class Disconnected : public std::runtime_error {
  public:
    using std::runtime_error::runtime_error;
};

class ByteStream {
  public:
    virtual ~ByteStream() = default;
    // Waits at most `timeout` for bytes and reads what is there, up to `n`. Returns the count
    // (0 = nothing arrived in time). Throws Disconnected when the device is gone.
    virtual std::size_t read_some(char* buf, std::size_t n, std::chrono::milliseconds timeout) = 0;
    // Writes all of `bytes`. Throws Disconnected when the device is gone.
    virtual void write(std::string_view bytes) = 0;
    // Drops bytes received but not yet read (stale lines from before we asked).
    virtual void discard_input() = 0;
    // For messages: "/dev/ttyUSB0 at 9600 8N1".
    virtual std::string describe() const = 0;
    // The transport's clock. A device runs on the host's monotonic clock; an in-memory stream
    // with a simulated clock (daq/memory_stream.hpp) advances its own as the driver waits, so a
    // trial runs as fast as the machine allows and its times are exact.
    virtual Clock::time_point now() const { return Clock::now(); }
    // Whether now() runs with the wall clock (a real port, a pty), or on a simulated clock of its
    // own that runs as fast as the machine allows (the memory stream).
    virtual bool real_time() const { return true; }
    // Lets `d` pass on that clock without reading.
    virtual void idle(std::chrono::milliseconds d) { std::this_thread::sleep_for(d); }
};

}  // namespace siloflux::daq
