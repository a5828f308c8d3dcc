// The start of a PNG as the PNG specification lays it out (the signature, then the IHDR chunk's
// length, type, width, height and the rest of its fields), then `tail`: enough for what the
// database reads of a picture. The real ones, drawn by the report, are tested in test_serve.cpp.
#pragma once

#include <cstdint>
#include <string>

namespace siloflux::test {

inline std::string png_head(std::uint32_t w, std::uint32_t h, const std::string& tail = "rest") {
    std::string s = "\x89PNG\r\n\x1a\n";
    s += std::string("\0\0\0\x0d", 4) + "IHDR";
    for (auto v : {w, h})
        for (int sh = 24; sh >= 0; sh -= 8) s += static_cast<char>((v >> sh) & 0xffU);
    s += std::string("\x08\x02\0\0\0", 5) + "CRC!" + tail;
    return s;
}

}  // namespace siloflux::test
