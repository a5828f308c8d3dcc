#include "pipeline/packing.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <unistd.h>
#include <zlib.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "config.hpp"
#include "pipeline/errors.hpp"

namespace siloflux::pipeline {

namespace fs = std::filesystem;

namespace {

// What a packing was made with, as `dem run` names it: the keys that must match a run that
// opens it (the aperture, the discharge, the outputs and the threads may differ).
nlohmann::json made_with(const DemArgs& a, const sim::dem::SiloConfig& c, double dt) {
    return {{"d", a.d_mm},
            {"d-std", a.d_std_mm},
            {"rho", a.rho},
            {"silo-d", a.silo_d_mm},
            {"grains", c.grains},
            {"seed", a.seed},
            {"dt", dt},
            {"e", a.e},
            {"E", a.E},
            {"nu", a.nu},
            {"mu-s", a.mu_s},
            {"mu-r", a.mu_r},
            {"fill", sim::dem::to_string(a.fill)},
            {"fall-s", a.fall_s}};
}

}  // namespace

namespace {

std::uint32_t crc32_of(const std::string& bytes) {
    uLong crc = crc32(0L, Z_NULL, 0);
    // (zlib takes a length of at most 4 GiB a call)
    for (std::size_t at = 0; at < bytes.size(); at += 1U << 30) {
        const auto n = static_cast<uInt>(std::min<std::size_t>(1U << 30, bytes.size() - at));
        crc = crc32(crc, reinterpret_cast<const Bytef*>(bytes.data() + at), n);
    }
    return static_cast<std::uint32_t>(crc);
}

void write_whole(const std::string& path, const std::string& bytes, const std::string& what) {
    const std::string tmp = path + ".partial";
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0)
        throw BadInput(
            fmt::format("{} {}: cannot write there: {}", what, path, std::strerror(errno)));
    std::size_t done = 0;
    while (done < bytes.size()) {
        const auto n = ::write(fd, bytes.data() + done, bytes.size() - done);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
            const int e = errno;
            ::close(fd);
            ::unlink(tmp.c_str());
            throw std::runtime_error(
                fmt::format("cannot write {} {}: {}", what, tmp, std::strerror(e)));
        }
        done += static_cast<std::size_t>(n);
    }
    if (::fsync(fd) != 0 || ::close(fd) != 0) {
        ::unlink(tmp.c_str());
        throw std::runtime_error(
            fmt::format("cannot write {} {}: {}", what, tmp, std::strerror(errno)));
    }
    std::error_code ec;
    fs::rename(tmp, path, ec);
    if (ec) throw std::runtime_error(fmt::format("cannot put {} in place: {}", path, ec.message()));
}

}  // namespace

nlohmann::json write_saved(const SavedKind& kind, const std::string& path, nlohmann::json header,
                           const std::string& bytes, const std::string& what) {
    header["format"] = kind.format;
    header[kind.size_key] = bytes.size();
    header[kind.crc_key] = crc32_of(bytes);
    write_whole(path, std::string(kind.magic) + "\n" + header.dump() + "\n" + bytes, what);
    return header;
}

SavedFile read_saved(const SavedKind& kind, const std::string& path,
                     std::initializer_list<const char*> keys) {
    std::ifstream f(path, std::ios::binary);
    if (!f)
        throw BadInput(
            fmt::format("{} {}: cannot open it: {}", kind.flag, path, std::strerror(errno)));
    std::string magic, line;
    std::getline(f, magic);
    if (magic != kind.magic)
        throw BadInput(fmt::format("{} {} is not a {} (`{}` writes them)", kind.flag, path,
                                   std::string(kind.magic).substr(9), kind.maker));
    std::getline(f, line);
    SavedFile out{nlohmann::json::parse(line, nullptr, false), {}};
    const auto& h = out.header;
    bool whole = h.is_object() && h.contains("format") && h.contains(kind.size_key) &&
                 h.contains(kind.crc_key) && h[kind.size_key].is_number_unsigned() &&
                 h[kind.crc_key].is_number_unsigned();
    for (const char* k : keys) whole = whole && h.contains(k);
    if (!whole) throw BadInput(fmt::format("{} {}: its header is damaged", kind.flag, path));
    if (h["format"] != kind.format)
        throw BadInput(fmt::format("{} {} is of format {}; this siloflux reads {}", kind.flag, path,
                                   h["format"].dump(), kind.format));
    const auto size = h[kind.size_key].get<std::size_t>();
    out.bytes.assign(size, '\0');
    f.read(out.bytes.data(), static_cast<std::streamsize>(size));
    const auto got = static_cast<std::size_t>(f.gcount());
    if (got != size)
        throw BadInput(fmt::format("{} {} is truncated: {} of its {} bytes are there", kind.flag,
                                   path, got, size));
    if (f.peek() != std::char_traits<char>::eof())
        throw BadInput(fmt::format("{} {} has bytes after its own: damaged", kind.flag, path));
    if (crc32_of(out.bytes) != h[kind.crc_key].get<std::uint32_t>())
        throw BadInput(
            fmt::format("{} {} is damaged: its checksum does not match", kind.flag, path));
    return out;
}

namespace {

std::string text_of(const nlohmann::json& v) {
    if (v.is_string()) return v.get<std::string>();
    if (v.is_number_float()) return fmt::format("{:.10g}", v.get<double>());
    return v.dump();
}

}  // namespace

nlohmann::json save_packing(const DemArgs& a, const std::string& path, bool progress_bar) {
    const auto c = a.config();
    {
        std::error_code ec;
        if (fs::is_directory(path, ec)) throw BadInput(fmt::format("--save {} is a folder", path));
        // The file must be possible before the fill, not found impossible after it.
        std::ofstream probe(path + ".partial");
        if (!probe)
            throw BadInput(
                fmt::format("--save {}: cannot write there: {}", path, std::strerror(errno)));
        probe.close();
        fs::remove(path + ".partial", ec);
    }
    sim::dem::Silo silo(c);
    const bool bar = progress_bar && ::isatty(STDERR_FILENO);
    silo.fill([&](double t, int inserted) {
        if (bar)
            fmt::print(stderr, "\r\033[Kfill: t = {:.2f} s, {}/{} grains in", t, inserted,
                       c.grains);
    });
    if (bar) fmt::print(stderr, "\n");
    std::ostringstream state;
    silo.save_state(state);
    const std::string bytes = state.str();
    double fill_kg = 0;
    for (std::size_t i = 0; i < silo.size(); ++i)
        if (silo.active(i)) fill_kg += silo.mass(i);
    const nlohmann::json header = {{"siloflux_version", version_string},
                                   {"made_with", made_with(a, c, silo.dt())},
                                   {"fill_s_simulated", silo.time()},
                                   {"fill_kg", fill_kg}};
    return write_saved(packing_kind, path, header, bytes, "the packing");
}

nlohmann::json load_packing(const DemArgs& a, const std::string& path, sim::dem::Silo& silo) {
    auto saved = read_saved(packing_kind, path, {"made_with"});
    const auto& header = saved.header;
    // The run's grains, silo, model, fill and step against the packing's, field by field.
    const auto c = a.config();
    const auto want = made_with(a, c, c.dt > 0 ? c.dt : c.safe_dt());
    const auto& have = header["made_with"];
    for (const auto& [key, v] : want.items()) {
        const bool same = have.contains(key) && (v.is_number() && have[key].is_number()
                                                     ? have[key].get<double>() == v.get<double>()
                                                     : have[key] == v);
        if (!same)
            throw BadInput(fmt::format(
                "--packing {} was made with --{} {}, and this run has --{} {}: make a packing "
                "for these grains (dem fill --save) or give the packing's value",
                path, key, have.contains(key) ? text_of(have[key]) : "(none)", key, text_of(v)));
    }
    std::istringstream in(std::move(saved.bytes));  // (moved: a packing's bytes held once)
    try {
        silo.load_state(in);
    } catch (const std::runtime_error& e) {
        throw BadInput(fmt::format("--packing {}: {}", path, e.what()));
    }
    return header;
}

}  // namespace siloflux::pipeline
