// What the line framer must return for a whole input, computed without it: the input cut at
// every CR and LF. Each terminated run of at most max_line_bytes is a line; each run longer
// than that, and an unterminated run at the end once it is longer, is one overflow. A line that
// began inside an overflow is never a line. Shared by test_protocol and the fuzz_line target.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "daq/ohaus_protocol.hpp"

namespace siloflux::test {

struct Framed {
    std::vector<std::string> lines;  // in order, terminators removed (empty ones included)
    std::uint64_t overflows = 0;
    bool operator==(const Framed&) const = default;
};

inline Framed frame_whole(std::string_view input,
                          std::size_t max_line = daq::ohaus::max_line_bytes) {
    Framed out;
    std::size_t start = 0;
    for (std::size_t i = 0; i < input.size(); ++i) {
        if (input[i] != '\r' && input[i] != '\n') continue;
        if (i - start > max_line)
            ++out.overflows;
        else
            out.lines.emplace_back(input.substr(start, i - start));
        start = i + 1;
    }
    if (input.size() - start > max_line) ++out.overflows;
    return out;
}

// The framer fed `input` in chunks cut at `cuts` (increasing offsets).
inline Framed frame_in_chunks(std::string_view input, const std::vector<std::size_t>& cuts,
                              std::size_t max_line = daq::ohaus::max_line_bytes) {
    Framed out;
    daq::ohaus::LineFramer framer(max_line);
    std::size_t from = 0;
    auto feed = [&](std::size_t to) {
        framer.push(input.substr(from, to - from));
        from = to;
        for (auto f = framer.next(); f.status != daq::ohaus::FrameStatus::need_more;
             f = framer.next())
            if (f.status == daq::ohaus::FrameStatus::line) out.lines.emplace_back(f.line);
    };
    for (auto c : cuts) feed(std::max(from, std::min(c, input.size())));
    feed(input.size());
    out.overflows = framer.overflows();
    return out;
}

}  // namespace siloflux::test
