// The dashboard's access token (`serve` on the lab network): read from a file the user gives,
// or made once, 128 random bits, into a file only its owner may read, and reused after that.
#pragma once

#include <string>

namespace siloflux::serve {

struct AccessToken {
    std::string token, file;
    bool made = false;  // made now (else read from the file)
};

// The token in `file`: its first line, without blanks. Throws std::invalid_argument naming the
// file when it is missing, shorter than 16 characters, or readable by others than its owner.
AccessToken read_token_file(const std::string& file);

// The default token file's token: made (32 hex digits from /dev/urandom, mode 0600, the folder
// made too) when the file is missing, else read as read_token_file does.
AccessToken default_token(const std::string& file);

// Where the default token lives: $XDG_CONFIG_HOME/siloflux/serve-token, else
// ~/.config/siloflux/serve-token.
std::string default_token_path();

}  // namespace siloflux::serve
