#include "pipeline/json_file.hpp"

#include <fmt/format.h>

#include <fstream>

#include "pipeline/errors.hpp"

namespace siloflux::pipeline {

nlohmann::json read_json_file(const std::string& path, const char* what) {
    std::ifstream f(path);
    if (!f) throw BadInput(fmt::format("cannot read the {} {}", what, path));
    try {
        return nlohmann::json::parse(f);
    } catch (const nlohmann::json::parse_error& e) {
        throw BadInput(fmt::format("{} is not valid JSON: {}", path, e.what()));
    }
}

}  // namespace siloflux::pipeline
