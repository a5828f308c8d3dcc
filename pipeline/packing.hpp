// A packing: a filled, settled silo saved to a file (`dem fill --save`), opened again by any
// number of runs with an aperture of their own (`dem run --packing`, the scenario key "packing"),
// as the paper makes one packing per grain size and reuses it for every aperture (S.III).
#pragma once

#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "pipeline/dem_runner.hpp"
#include "sim/dem/silo.hpp"

namespace siloflux::pipeline {

// The file: a first line "siloflux packing", a second with the JSON header (the format, the
// siloflux version, what made it: the grains, the silo, the contact model, the fill, the seed,
// the step; the fill's time and grain count; the state's size and CRC-32), then the state's
// bytes (Silo::save_state). Written into a temporary file, fsynced and renamed into place: a
// kill at any moment leaves the old file or the new one, whole.
inline constexpr const char* packing_magic = "siloflux packing";
inline constexpr int packing_format = 1;

// Fills the silo of `a` (its aperture plugged), lets it settle and saves it to `path`; returns
// the header written. Throws BadInput for bad arguments or a path that cannot be written.
nlohmann::json save_packing(const DemArgs& a, const std::string& path, bool progress_bar);

// Makes `silo` (built from `a`'s configuration) the packing in `path`. Refuses, with BadInput
// naming the file and the field, a packing whose grains, silo, contact model, fill, seed or step
// differ from `a`'s, and a file that is truncated, damaged (its CRC) or not a packing. Returns
// its header.
nlohmann::json load_packing(const DemArgs& a, const std::string& path, sim::dem::Silo& silo);

// What packings and checkpoints share: the CRC-32 of their bytes (zlib's), and their write:
// into PATH.partial, fsynced, renamed into place (the old file, or the new one, whole). `what`
// names the file in messages ("the packing").
std::uint32_t crc32_of(const std::string& bytes);
void write_whole(const std::string& path, const std::string& bytes, const std::string& what);

}  // namespace siloflux::pipeline
