// A serial line's format (baud, data bits, parity, stop bits), and what a UART receives when the
// two ends of a line disagree on it.
//
// A wrong setting does not make a line silent: bytes arrive, but not the bytes sent. The model
// here sends each byte as its bits on the wire (start bit, data bits low bit first, parity,
// stop bits) and samples them as a receiver set to another format does, in the middle of each
// of its own bit times. What a receiver does with a byte whose parity or stop bit is wrong is
// the termios setting the serial port uses: with parity off (IGNPAR) it drops the byte, with
// parity on (INPCK) it delivers a NUL in its place. A pseudo-terminal shows only the baud the
// host set (Linux keeps a pty at 8 data bits, no parity), so the simulated balance on a pty
// models the baud only, and the in-memory stream models every field.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace siloflux::daq {

enum class Parity { none, odd, even };

struct LineFormat {
    unsigned baud = 9600;
    unsigned data_bits = 8;  // 5..8
    Parity parity = Parity::none;
    unsigned stop_bits = 1;  // 1 or 2

    // "8N1", "7E1".
    std::string frame() const;
    // "9600 8N1".
    std::string to_string() const;
    // The command-line flags that select this format, from the defaults (9600 8N1): "--baud
    // 19200 --parity even --data-bits 7"; empty for 9600 8N1.
    std::string flags() const;
    bool operator==(const LineFormat&) const = default;
};

// The bytes a receiver set to `rx` delivers when a transmitter set to `tx` sends `bytes` back to
// back on a line that was idle before them. Equal formats give the bytes unchanged (with fewer
// than 8 data bits, each byte's low bits).
std::string uart_transfer(std::string_view bytes, const LineFormat& tx, const LineFormat& rx);

// The OHAUS Explorer's RS-232 menu: its baud rates (1200 to 38400) and its data formats
// (8N1, 7E1, 7O1, 8E1, 8O1, 7N2), each with the baud 0.
const std::vector<unsigned>& explorer_bauds();
const std::vector<LineFormat>& explorer_frames();

}  // namespace siloflux::daq
