#include "daq/base64.hpp"

#include <boost/archive/iterators/base64_from_binary.hpp>
#include <boost/archive/iterators/binary_from_base64.hpp>
#include <boost/archive/iterators/transform_width.hpp>

#include <algorithm>

namespace siloflux::daq {

namespace it = boost::archive::iterators;

std::string base64_encode(std::string_view bytes) {
    using Enc = it::base64_from_binary<it::transform_width<const char*, 6, 8>>;
    std::string out(Enc(bytes.data()), Enc(bytes.data() + bytes.size()));
    out.append((3 - bytes.size() % 3) % 3, '=');
    return out;
}

std::optional<std::string> base64_decode(std::string_view text) {
    if (text.size() % 4 != 0) return std::nullopt;
    const std::size_t pad = text.size() >= 1 && text.back() == '='
                                ? (text.size() >= 2 && text[text.size() - 2] == '=' ? 2 : 1)
                                : 0;
    const auto body = text.substr(0, text.size() - pad);
    auto in_alphabet = [](char c) {
        return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') ||
               c == '+' || c == '/';
    };
    if (!std::all_of(body.begin(), body.end(), in_alphabet)) return std::nullopt;
    using Dec = it::transform_width<it::binary_from_base64<const char*>, 8, 6>;
    std::string out(Dec(body.data()), Dec(body.data() + body.size()));
    // The last group's bits beyond the bytes it carries are not bytes.
    out.resize(body.size() * 3 / 4);
    return out;
}

}  // namespace siloflux::daq
