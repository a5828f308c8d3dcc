// Base64 (RFC 4648, with '=' padding) for the bytes a text file carries: a siloflux JSON
// export's pictures. Boost.Archive's dataflow iterators do the work.
#pragma once

#include <optional>
#include <string>
#include <string_view>

namespace siloflux::daq {

std::string base64_encode(std::string_view bytes);
// nullopt for text that is not base64: a length that is not a multiple of 4, a character
// outside the alphabet, padding anywhere but at the end.
std::optional<std::string> base64_decode(std::string_view text);

}  // namespace siloflux::daq
