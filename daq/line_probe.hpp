// Finding a balance's serial settings: each of the Explorer's baud rates and data formats in
// turn, asked PV, until one answers in valid lines.
//
// The probe opens the line at each setting through a function the caller gives (a serial port,
// or the in-memory stream with its UART model), so the same search runs at the bench and in the
// tests. A setting counts only when a whole line arrives in clean ASCII and reads as a line the
// balance prints (its version, ES, OK!, a weight): a wrong setting delivers bytes, often most of
// a line's letters, but never such a line.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "daq/byte_stream.hpp"
#include "daq/ohaus_balance.hpp"
#include "daq/uart.hpp"

namespace siloflux::daq {

// The line opened again at another setting. Throws what opening the port throws.
using OpenLineAt = std::function<std::unique_ptr<ByteStream>(const LineFormat&)>;

struct ProbeTry {
    LineFormat format;
    std::uint64_t bytes = 0;  // bytes that arrived while it listened
    bool valid = false;       // a valid line among them
    std::string error;        // the setting could not be applied (the port refused it)
};

struct ProbeResult {
    std::optional<LineFormat> found;  // the first setting with a valid line
    BalanceInfo info;                 // with `found`: its PV and PSN answers
    std::vector<ProbeTry> tries;      // in the order tried
    double seconds = 0;               // on the line's clock
    // "OHAUS balance EX602 ..., serial 8033..., at 19200 7E1"; or what nothing answering means.
    std::string summary() const;
    bool bytes_arrived() const;
};

struct ProbeOptions {
    // Tried in this order; the default is likely_formats().
    std::vector<LineFormat> candidates;
    // How long a setting that stays silent is listened to, beyond the time a few characters
    // take on the wire; a setting where bytes come is listened to until they pause.
    std::chrono::milliseconds listen{120};
    std::chrono::milliseconds setup_timeout{1000};  // the PV/PSN exchange at the setting found
};

// The Explorer's 36 settings (explorer_bauds() × explorer_frames()), the factory setting 9600
// 8N1 first, then the other rates by how often OHAUS kits ship with them, each with 8N1 first.
std::vector<LineFormat> likely_formats();

// Whether these bytes, as received, hold a whole line a balance prints, in clean ASCII and ended
// by CR LF: what tells a right setting from a wrong one.
bool is_valid_answer(std::string_view bytes);

// Tries each candidate until one answers (or none does). Throws PortInUse (and any error of the
// first opening): a port that cannot be opened at all is not a wrong setting.
ProbeResult probe_line(const OpenLineAt& open, const ProbeOptions& options = {});

// probe_line on a serial port: `port`'s path, flow control and so on kept, each candidate's
// baud and format set in turn.
struct SerialSettings;
ProbeResult probe_serial_port(const SerialSettings& port, const ProbeOptions& options = {});

// What to tell a user whose setting got no valid line (`failure`, the driver's message), once
// the probe has looked: "bytes arrive on /dev/ttyUSB0 but no valid line at 9600 8N1; the
// balance answers at 19200 7E1: use --baud 19200 --parity even --data-bits 7 (or --baud auto)",
// or `failure` and that no other setting answered either.
std::string wrong_setting_message(const std::string& failure, const std::string& port,
                                  const LineFormat& tried, bool bytes_arrived,
                                  const ProbeResult& probe);

}  // namespace siloflux::daq
