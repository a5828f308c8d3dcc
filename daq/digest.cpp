#include "daq/digest.hpp"

#include <fmt/format.h>
#include <openssl/evp.h>

#include <array>
#include <fstream>
#include <memory>
#include <stdexcept>

namespace siloflux::daq {

namespace {

struct Sha256 {
    std::unique_ptr<EVP_MD_CTX, decltype(&EVP_MD_CTX_free)> ctx{EVP_MD_CTX_new(), &EVP_MD_CTX_free};
    Sha256() {
        if (!ctx || EVP_DigestInit_ex(ctx.get(), EVP_sha256(), nullptr) != 1)
            throw std::runtime_error("SHA-256 is not available (OpenSSL)");
    }
    void add(std::string_view b) { EVP_DigestUpdate(ctx.get(), b.data(), b.size()); }
    std::string hex() {
        std::array<unsigned char, EVP_MAX_MD_SIZE> md{};
        unsigned int n = 0;
        EVP_DigestFinal_ex(ctx.get(), md.data(), &n);
        std::string out;
        for (unsigned int i = 0; i < n; ++i) out += fmt::format("{:02x}", md[i]);
        return out;
    }
};

}  // namespace

std::string sha256_hex(std::string_view bytes) {
    Sha256 h;
    h.add(bytes);
    return h.hex();
}

std::string sha256_of_files(const std::vector<std::string>& paths) {
    Sha256 h;
    for (const auto& p : paths) {
        std::ifstream f(p, std::ios::binary);
        if (!f) throw std::runtime_error(fmt::format("cannot read {}", p));
        std::string bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
        h.add(fmt::format("{}\n", bytes.size()));
        h.add(bytes);
    }
    return h.hex();
}

}  // namespace siloflux::daq
