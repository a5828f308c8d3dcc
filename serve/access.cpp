#include "serve/access.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/stat.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <stdexcept>

namespace siloflux::serve {

namespace fs = std::filesystem;

std::string default_token_path() {
    if (const char* x = std::getenv("XDG_CONFIG_HOME"); x && *x)
        return (fs::path(x) / "siloflux" / "serve-token").string();
    const char* home = std::getenv("HOME");
    return (fs::path(home && *home ? home : ".") / ".config" / "siloflux" / "serve-token").string();
}

AccessToken read_token_file(const std::string& file) {
    struct stat st {};
    if (::stat(file.c_str(), &st) != 0)
        throw std::invalid_argument(fmt::format("--token-file {}: {}", file, std::strerror(errno)));
    if ((st.st_mode & 077) != 0)
        throw std::invalid_argument(fmt::format(
            "--token-file {} may be read by others than its owner (mode {:04o}): the token is "
            "the dashboard's key; chmod 600 {}",
            file, st.st_mode & 07777, file));
    std::ifstream f(file);
    std::string line;
    std::getline(f, line);
    std::string token;
    for (char c : line)
        if (c != ' ' && c != '\t' && c != '\r') token += c;
    if (token.size() < 16)
        throw std::invalid_argument(fmt::format(
            "--token-file {}: its first line holds {} characters; a token needs at least 16 "
            "(serve makes one of 32 when it is given no file)",
            file, token.size()));
    return {token, file, false};
}

AccessToken default_token(const std::string& file) {
    std::error_code ec;
    if (fs::exists(file, ec)) return read_token_file(file);
    fs::create_directories(fs::path(file).parent_path(), ec);
    std::array<unsigned char, 16> bits{};
    {
        std::ifstream r("/dev/urandom", std::ios::binary);
        r.read(reinterpret_cast<char*>(bits.data()), bits.size());
        if (!r) throw std::runtime_error("cannot read 16 random bytes from /dev/urandom");
    }
    std::string token;
    for (unsigned char b : bits) token += fmt::format("{:02x}", b);
    // Made with mode 0600 from the start (O_EXCL: never another's file), written whole.
    const int fd = ::open(file.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
    if (fd < 0)
        throw std::runtime_error(
            fmt::format("cannot make the token file {}: {}", file, std::strerror(errno)));
    const std::string text = token + "\n";
    const bool ok = ::write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size()) &&
                    ::fsync(fd) == 0;
    ::close(fd);
    if (!ok) {
        fs::remove(file, ec);
        throw std::runtime_error(fmt::format("cannot write the token file {}", file));
    }
    return {token, file, true};
}

}  // namespace siloflux::serve
