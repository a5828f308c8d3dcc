#include "pipeline/open_for_reading.hpp"

#include <fmt/format.h>

namespace siloflux::pipeline {

db::Database open_for_reading(const std::string& path) {
    auto note = [&](const db::Database& d) {
        static bool said = false;
        if (d.immutable() && !said) {
            fmt::print(stderr,
                       "siloflux: {} is in a folder that may not be written: reading it as it is "
                       "(nothing is written)\n",
                       path);
            said = true;
        }
    };
    try {
        db::Database d(path, db::OpenMode::read_only);
        note(d);
        return d;
    } catch (const db::OlderSchema&) {
        { db::Database upgrade(path, db::OpenMode::existing); }  // refused where read-only
        db::Database d(path, db::OpenMode::read_only);
        note(d);
        return d;
    }
}

}  // namespace siloflux::pipeline
