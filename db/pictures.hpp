// Pictures stored with a trial: a simulated run's slices through the silo's axis (PNG), shown
// on the dashboard's trial page. The one place they are written and read.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "db/database.hpp"

namespace siloflux::db {

struct TrialPicture {
    std::string name;                 // [a-z0-9][a-z0-9_-]*, unique within the trial: slice_mid
    std::string caption;              // what it shows, for a reader
    std::optional<double> t_s;        // the moment it shows (a DEM run's time since the opening)
    std::string png;                  // the file's bytes
    int width_px = 0, height_px = 0;  // read from the PNG by store_trial_pictures
    std::string created_utc{};        // empty: now (a copy of a trial keeps the original's)
};

// Stores the pictures of one trial in one transaction: all or none. Throws BadInput for an
// unknown trial, a name that is not [a-z0-9][a-z0-9_-]* or is already stored with the trial,
// or bytes that are not a PNG.
void store_trial_pictures(Database& db, std::int64_t trial_id,
                          const std::vector<TrialPicture>& pictures);
// A trial's pictures in the order they were stored, without their bytes (png left empty).
std::vector<TrialPicture> list_trial_pictures(const Database& db, std::int64_t trial_id);
// One picture with its bytes, if the trial has one of that name.
std::optional<TrialPicture> load_trial_picture(const Database& db, std::int64_t trial_id,
                                               const std::string& name);
// The stored size of a trial's pictures, in bytes (`trials show` says it).
std::int64_t trial_pictures_bytes(const Database& db, std::int64_t trial_id);

}  // namespace siloflux::db
