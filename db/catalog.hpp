// The lab's catalog: grain batches, apertures, silos and balances. Trials refer to it.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "db/database.hpp"

namespace siloflux::db {

struct Grain {
    std::int64_t id = 0;
    std::string name, material;
    double d_mm = 0;
    std::optional<double> d_std_mm, rho_kg_m3, phi_cyl;
};
struct Aperture {
    std::int64_t id = 0;
    std::string name, material;
    double D_mm = 0;
    std::optional<double> thickness_mm;
};
struct Silo {
    std::int64_t id = 0;
    std::string name, material;
    double diameter_mm = 0;
};

// Each add validates its values (BadInput naming the field) and returns the new id; a name that
// exists already is a BadInput too.
std::int64_t add_grain(Database& db, const Grain& g);
std::int64_t add_aperture(Database& db, const Aperture& a);
std::int64_t add_silo(Database& db, const Silo& s);
// The entry of that name, added first if missing. Atomic (INSERT ... ON CONFLICT DO NOTHING,
// then SELECT): two processes registering the same entry at once both get it. The entry
// returned may differ from the one given in its other fields (an older one of that name): the
// caller compares what matters to it.
Grain ensure_grain(Database& db, const Grain& g);
Aperture ensure_aperture(Database& db, const Aperture& a);
Silo ensure_silo(Database& db, const Silo& s);
// The balance by model and serial number, added on first use; atomic as above.
std::int64_t ensure_balance(Database& db, const std::string& model, const std::string& serial,
                            std::optional<double> capacity_g, std::optional<double> readability_g);

std::vector<Grain> list_grains(const Database& db);
std::vector<Aperture> list_apertures(const Database& db);
std::vector<Silo> list_silos(const Database& db);

// By name; apertures also by diameter in mm when exactly one has it. Throws BadInput naming the
// value and what exists.
Grain find_grain(const Database& db, const std::string& name);
Aperture find_aperture(const Database& db, const std::string& name_or_D);
Silo find_silo(const Database& db, const std::string& name);

// Refuses (BadInput) a trial whose grain, aperture and silo, by id, cannot go together: the
// aperture no wider than a grain (D/d <= 1: nothing can pass), or no narrower than the silo.
// An id not given is not checked.
void check_fit(const Database& db, std::optional<std::int64_t> grain_id,
               std::optional<std::int64_t> aperture_id, std::optional<std::int64_t> silo_id);

// The paper's catalog (Supplement Tables S1 and S2, and its three silos). Entries whose names
// exist already are left alone. Returns how many were added.
int load_paper_catalog(Database& db);

}  // namespace siloflux::db
