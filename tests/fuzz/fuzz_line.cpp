// libFuzzer target: the OHAUS line layer on arbitrary bytes, as a serial line can deliver them.
// Framing, parsing and the raw-line escaping must never crash, and escaping must round-trip.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "daq/ohaus_balance.hpp"
#include "daq/ohaus_protocol.hpp"

using namespace siloflux::daq;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    std::string_view bytes(reinterpret_cast<const char*>(data), size);
    // The framer fed in two chunks split at a point taken from the input, as reads split lines.
    LineFramer framer;
    std::size_t cut = size ? data[0] % (size + 1) : 0;
    auto a = framer.push(bytes.substr(0, cut), Clock::time_point{});
    auto b = framer.push(bytes.substr(cut), Clock::time_point{});
    for (const auto* lines : {&a, &b})
        for (const auto& l : *lines) {
            auto raw = ohaus::escape_raw(l.bytes);
            auto back = ohaus::unescape_raw(raw);
            if (!back || *back != l.bytes)
                std::abort();  // the stored raw line must give the bytes back
        }
    // The parser on the whole buffer as one line, and the unescaper on arbitrary text.
    (void)ohaus::parse_line(bytes);
    (void)ohaus::unescape_raw(bytes);
    return 0;
}
