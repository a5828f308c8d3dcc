#include "pipeline/json_file.hpp"

#include <fmt/format.h>

#include <fstream>
#include <set>
#include <vector>

#include "pipeline/errors.hpp"

namespace siloflux::pipeline {

namespace {

// nlohmann-json keeps the last of two equal keys in one object, so a scenario that gives "D"
// twice would run with the second without a word. The parser's callback sees each key as it is
// read: one set of keys per open object.
class DuplicateKeys {
  public:
    explicit DuplicateKeys(const std::string& path) : path_(path) {}
    bool operator()(int /*depth*/, nlohmann::json::parse_event_t event, nlohmann::json& parsed) {
        using E = nlohmann::json::parse_event_t;
        if (event == E::object_start) {
            open_.emplace_back();
        } else if (event == E::object_end) {
            if (!open_.empty()) open_.pop_back();
        } else if (event == E::key && !open_.empty()) {
            auto key = parsed.get<std::string>();
            names_.resize(open_.size() - 1);
            names_.push_back(key);
            if (!open_.back().insert(key).second)
                throw BadInput(fmt::format(
                    "{}: the key {} is given twice in one object; which one is meant cannot be "
                    "told, so neither is taken",
                    path_, where()));
        }
        return true;
    }

  private:
    std::string where() const {
        std::string w;
        for (const auto& n : names_) w += (w.empty() ? "" : ".") + fmt::format("\"{}\"", n);
        return w;
    }
    const std::string& path_;
    std::vector<std::set<std::string>> open_;
    std::vector<std::string> names_;  // the key of each open object, down to the one read
};

}  // namespace

nlohmann::json read_json_file(const std::string& path, const char* what) {
    std::ifstream f(path);
    if (!f) throw BadInput(fmt::format("cannot read the {} {}", what, path));
    try {
        return nlohmann::json::parse(f, DuplicateKeys(path));
    } catch (const nlohmann::json::parse_error& e) {
        throw BadInput(fmt::format("{} is not valid JSON: {}", path, e.what()));
    }
}

}  // namespace siloflux::pipeline
