#include "daq/line_probe.hpp"

#include <fmt/format.h>

#include <algorithm>

#include "daq/ohaus_protocol.hpp"
#include "daq/serial_port.hpp"

namespace siloflux::daq {

using std::chrono::duration_cast;
using std::chrono::milliseconds;

std::vector<LineFormat> likely_formats() {
    // 9600 is the factory setting; 2400 the USB kits' (docs/ohaus-protocol.md, §RS-232).
    static const unsigned order[] = {9600, 2400, 19200, 4800, 38400, 1200};
    std::vector<LineFormat> out;
    for (unsigned baud : order)
        for (LineFormat f : explorer_frames()) {
            f.baud = baud;
            out.push_back(f);
        }
    return out;
}

bool is_valid_answer(std::string_view bytes) {
    // A balance ends every line with CR LF (its end of line is not selectable). Under a wrong
    // setting the two rarely both survive, and the text between them never stays clean.
    std::size_t from = 0;
    for (auto end = bytes.find("\r\n"); end != std::string_view::npos;
         from = end + 2, end = bytes.find("\r\n", from)) {
        const auto line = bytes.substr(from, end - from);
        if (line.empty()) continue;
        if (!std::all_of(line.begin(), line.end(), [](char c) { return c >= 0x20 && c <= 0x7e; }))
            continue;
        switch (ohaus::parse_line(line).kind) {
            case ohaus::LineKind::weight:
            case ohaus::LineKind::ok:
            case ohaus::LineKind::error:
            case ohaus::LineKind::header:
            case ohaus::LineKind::overload:
            case ohaus::LineKind::underload:
                return true;
            default:
                break;
        }
    }
    return false;
}

namespace {

// The time `chars` characters take on the wire at `f` (start, data, parity and stop bits).
milliseconds wire_time(const LineFormat& f, std::size_t chars) {
    const unsigned bits = 1 + f.data_bits + (f.parity != Parity::none ? 1 : 0) + f.stop_bits;
    return milliseconds(1 + static_cast<long>(chars) * bits * 1000 / f.baud);
}

ProbeTry listen_at(ByteStream& line, const LineFormat& f, const ProbeOptions& o) {
    ProbeTry t{f, 0, false, {}};
    line.discard_input();
    // The CR LF first ends whatever the tries before left in the balance's command buffer.
    line.write("\r\n" + ohaus::cmd_print_version());
    // Silence for the listening time (and a few characters' time on the wire) ends the try;
    // once bytes come, a pause of a few characters does (the answer is over), or the time of a
    // long answer in all.
    const auto start = line.now();
    const auto silent_until = start + o.listen + wire_time(f, 8);
    const auto longest = start + o.listen + wire_time(f, 160);
    const auto pause = milliseconds(60) + wire_time(f, 4);
    auto last_byte = start;
    std::string got;
    char buf[256];
    for (;;) {
        const auto deadline = t.bytes == 0 ? silent_until : std::min(longest, last_byte + pause);
        if (line.now() >= deadline) break;
        const auto left = duration_cast<milliseconds>(deadline - line.now()) + milliseconds(1);
        const std::size_t n = line.read_some(buf, sizeof buf, left);
        if (n == 0) continue;
        got.append(buf, n);
        t.bytes += n;
        last_byte = line.now();
        if (is_valid_answer(got)) {
            t.valid = true;
            break;
        }
    }
    return t;
}

}  // namespace

ProbeResult probe_line(const OpenLineAt& open, const ProbeOptions& options) {
    ProbeResult r;
    const auto candidates = options.candidates.empty() ? likely_formats() : options.candidates;
    double seconds = 0;
    for (std::size_t i = 0; i < candidates.size(); ++i) {
        const auto& f = candidates[i];
        std::unique_ptr<ByteStream> line;
        try {
            line = open(f);
        } catch (const PortInUse&) {
            throw;
        } catch (const std::exception& e) {
            if (i == 0) throw;  // the port itself, not this setting
            r.tries.push_back({f, 0, false, e.what()});
            continue;
        }
        const auto t0 = line->now();
        auto t = listen_at(*line, f, options);
        if (t.valid) {
            BalanceSettings bs;
            bs.setup_timeout = options.setup_timeout;
            bs.select_grams = false;
            bs.select_weighing = false;
            OhausBalance balance(*line, bs);
            try {
                r.info = balance.set_up();
                r.found = f;
            } catch (const SetupError&) {  // a valid line, then no answer: not this one
                t.valid = false;
            }
        }
        seconds += std::chrono::duration<double>(line->now() - t0).count();
        r.tries.push_back(t);
        if (r.found) break;
    }
    r.seconds = seconds;
    return r;
}

ProbeResult probe_serial_port(const SerialSettings& port, const ProbeOptions& options) {
    return probe_line(
        [&port](const LineFormat& f) -> std::unique_ptr<ByteStream> {
            SerialSettings s = port;
            s.set_format(f);
            return std::make_unique<SerialPort>(s);
        },
        options);
}

bool ProbeResult::bytes_arrived() const {
    return std::any_of(tries.begin(), tries.end(), [](const ProbeTry& t) { return t.bytes > 0; });
}

std::string ProbeResult::summary() const {
    if (found)
        return fmt::format(
            "OHAUS balance {}, serial {}, at {} (found in {:.1f} s, {} setting{} "
            "tried)",
            info.version, info.serial.empty() ? "not given" : info.serial, found->to_string(),
            seconds, tries.size(), tries.size() == 1 ? "" : "s");
    return fmt::format(
        "no balance answered at any of {} settings (1200 to 38400 baud; 8N1, 7E1, 7O1, 8E1, 8O1, "
        "7N2) in {:.1f} s{}",
        tries.size(), seconds,
        bytes_arrived() ? ": bytes arrived, but never a valid line (another device, or a "
                          "format the Explorer does not offer)"
                        : ": nothing arrived (is the balance on, RS-232 enabled in its menu, "
                          "and the cable a straight one?)");
}

std::string wrong_setting_message(const std::string& failure, const std::string& port,
                                  const LineFormat& tried, bool bytes_arrived,
                                  const ProbeResult& probe) {
    if (!probe.found)
        return fmt::format(
            "{}; no setting of the Explorer's menu got a valid line either ({} "
            "tried in {:.1f} s)",
            failure, probe.tries.size(), probe.seconds);
    const std::string what =
        bytes_arrived
            ? fmt::format("bytes arrive on {} but no valid line at {}", port, tried.to_string())
            : fmt::format("nothing answered on {} at {}", port, tried.to_string());
    if (*probe.found == tried)
        return fmt::format(
            "{}; it answers at {} now (it may have been busy, or just switched "
            "on): try again",
            what, tried.to_string());
    const auto flags = probe.found->flags();
    return fmt::format("{}; the balance answers at {}: use {} (or --baud auto)", what,
                       probe.found->to_string(), flags.empty() ? "the default 9600 8N1" : flags);
}

}  // namespace siloflux::daq
