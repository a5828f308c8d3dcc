// libFuzzer target: the OHAUS line layer on arbitrary bytes, as a serial line can deliver them.
// Framing, parsing and the raw-line escaping must never crash, and escaping must round-trip.
// The framer's property: fed in chunks, it returns exactly the lines of the whole input cut at
// its CR and LF bytes, each starting at the input's start or right after a line end, with no
// overflow inside (tests/line_oracle.hpp); a line begun in noise never comes out.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "daq/ohaus_balance.hpp"
#include "daq/ohaus_protocol.hpp"
#include "tests/line_oracle.hpp"

using namespace siloflux::daq;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    std::string_view bytes(reinterpret_cast<const char*>(data), size);
    // Two cut points taken from the input, as reads split lines.
    std::size_t cut1 = size ? data[0] % (size + 1) : 0;
    std::size_t cut2 = size > 1 ? cut1 + data[1] % (size - cut1 + 1) : cut1;
    if (siloflux::test::frame_in_chunks(bytes, {cut1, cut2}) != siloflux::test::frame_whole(bytes))
        std::abort();
    // The driver's receiver on the same chunks: every line's raw bytes must round-trip.
    LineReceiver receiver;
    auto a = receiver.push(bytes.substr(0, cut1), Clock::time_point{});
    auto b = receiver.push(bytes.substr(cut1), Clock::time_point{});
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
