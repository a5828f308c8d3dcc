// A packing: a filled, settled silo saved to a file (`dem fill --save`), opened again by any
// number of runs with an aperture of their own (`dem run --packing`, the scenario key "packing"),
// as the paper makes one packing per grain size and reuses it for every aperture (S.III).
#pragma once

#include <cstdint>
#include <initializer_list>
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
// What packings and checkpoints share: a file of a first line naming its kind (`kind.magic`), a
// JSON header with the format, the bytes' size and CRC-32 (zlib's), then the bytes; written into
// PATH.partial, fsynced, renamed into place (the old file, or the new one, whole).
struct SavedKind {
    const char* magic;     // the first line
    int format;            // the header's "format" this siloflux reads and writes
    const char* flag;      // the flag that names such a file in messages ("--packing")
    const char* maker;     // what writes one ("dem fill --save")
    const char* size_key;  // the header's keys of the bytes' size and CRC-32
    const char* crc_key;
};
struct SavedFile {
    nlohmann::json header;
    std::string bytes;
};
// Adds the format, size and CRC to `header` and writes the file; `what` names it in messages.
// Returns the header written.
nlohmann::json write_saved(const SavedKind& kind, const std::string& path, nlohmann::json header,
                           const std::string& bytes, const std::string& what);
// The file, checked whole: BadInput naming the flag and file when it cannot be opened, is not
// of the kind, lacks one of `keys` in its header, is of another format, is truncated, has bytes
// after its own or fails its CRC.
SavedFile read_saved(const SavedKind& kind, const std::string& path,
                     std::initializer_list<const char*> keys);

inline constexpr SavedKind packing_kind{
    "siloflux packing", 1, "--packing", "dem fill --save", "state_bytes", "state_crc32"};

// Fills the silo of `a` (its aperture plugged), lets it settle and saves it to `path`; returns
// the header written. Throws BadInput for bad arguments or a path that cannot be written.
nlohmann::json save_packing(const DemArgs& a, const std::string& path, bool progress_bar);

// Makes `silo` (built from `a`'s configuration) the packing in `path`. Refuses, with BadInput
// naming the file and the field, a packing whose grains, silo, contact model, fill, seed or step
// differ from `a`'s, and a file that is truncated, damaged (its CRC) or not a packing. Returns
// its header.
nlohmann::json load_packing(const DemArgs& a, const std::string& path, sim::dem::Silo& silo);

}  // namespace siloflux::pipeline
