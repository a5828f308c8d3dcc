// The SHA-256 of bytes and of files (OpenSSL's libcrypto): what an import records of its source,
// so that the same bytes are imported once.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace siloflux::daq {

// Lower-case hex, 64 characters.
std::string sha256_hex(std::string_view bytes);
// Of the files' bytes one after the other, each preceded by its size (so that two files are
// never the same as one). Throws std::runtime_error naming a file that cannot be read.
std::string sha256_of_files(const std::vector<std::string>& paths);

}  // namespace siloflux::daq
