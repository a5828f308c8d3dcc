#include "db/catalog.hpp"

#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <SQLiteCpp/Transaction.h>
#include <fmt/format.h>

#include <cctype>
#include <charconv>
#include <cmath>
#include <string_view>
#include <utility>

#include "core/range.hpp"
#include "db/bind.hpp"

namespace siloflux::db {

namespace {

using detail::bind_opt;
using detail::column_opt;

void require_name(const std::string& what, const std::string& name) {
    if (name.empty()) throw BadInput(fmt::format("{}: the name is empty", what));
    if (name.size() > 64)
        throw BadInput(fmt::format("{}: the name '{}' is longer than 64 characters", what, name));
    if (name.find_first_not_of(" \t") == std::string::npos)
        throw BadInput(fmt::format("{}: the name is only blanks", what));
    if (std::isspace(static_cast<unsigned char>(name.front())) ||
        std::isspace(static_cast<unsigned char>(name.back())))
        throw BadInput(fmt::format(
            "{}: the name '{}' starts or ends with a blank, which no one would type", what, name));
    for (unsigned char c : name)
        if (c < 0x20 || c == 0x7f)
            throw BadInput(
                fmt::format("{}: the name holds a control character ({:#04x})", what, c));
}

// The sizes a granular lab's catalog can hold: a few times its largest grain, aperture and silo.
void require_in(Range range, const char* field, double v) { range.require<BadInput>(field, v); }

bool name_exists(Database& db, const char* table, const std::string& name) {
    SQLite::Statement q(db.sql(), fmt::format("SELECT 1 FROM {} WHERE name = ?", table));
    q.bind(1, name);
    return q.executeStep();
}

// Names are unique across grains, apertures and silos, so that `catalog show NAME` and every
// --grain/--aperture/--silo mean one thing: a name another kind has is refused.
void require_unused_elsewhere(Database& db, const char* table, const std::string& name) {
    static const std::pair<const char*, const char*> kinds[] = {
        {"grains", "a grain batch"}, {"apertures", "an aperture"}, {"silos", "a silo"}};
    for (const auto& [t, what] : kinds)
        if (std::string_view(t) != table && name_exists(db, t, name))
            throw BadInput(fmt::format(
                "'{}' is the name of {} already: catalog names are unique across grains, "
                "apertures and silos",
                name, what));
}

void check_grain(const Grain& g) {
    require_name("grain", g.name);
    require_in(Range::above(0, 100, "mm"), "grain d", g.d_mm);
    if (g.d_std_mm)  // (the DEM's own bound: a wider spread is another kind of material)
        require_in(Range::below(0, 0.3 * g.d_mm, "mm (0.3 d)"), "grain d std", *g.d_std_mm);
    if (g.rho_kg_m3) require_in(Range::above(0, 25000, "kg/m3"), "grain density", *g.rho_kg_m3);
    if (g.phi_cyl) require_in(Range::open(0, 1), "phi_cyl", *g.phi_cyl);
}

void check_aperture(const Aperture& a) {
    require_name("aperture", a.name);
    require_in(Range::above(0, 5000, "mm"), "aperture D", a.D_mm);
    if (a.thickness_mm)
        require_in(Range::above(0, 1000, "mm"), "aperture thickness", *a.thickness_mm);
}

void check_silo(const Silo& s) {
    require_name("silo", s.name);
    require_in(Range::above(0, 10000, "mm"), "silo diameter", s.diameter_mm);
}

// The INSERT of each kind; `tail` is "" (add: a name that exists fails) or an ON CONFLICT
// clause (ensure).
void insert_grain(Database& db, const Grain& g, const char* tail) {
    SQLite::Statement st(db.sql(),
                         fmt::format("INSERT INTO grains (name, material, d_mm, "
                                     "d_std_mm, rho_kg_m3, phi_cyl) VALUES (?,?,?,?,?,?){}",
                                     tail));
    st.bind(1, g.name);
    st.bind(2, g.material);
    st.bind(3, g.d_mm);
    bind_opt(st, 4, g.d_std_mm);
    bind_opt(st, 5, g.rho_kg_m3);
    bind_opt(st, 6, g.phi_cyl);
    st.exec();
}

void insert_aperture(Database& db, const Aperture& a, const char* tail) {
    SQLite::Statement st(db.sql(), fmt::format("INSERT INTO apertures (name, D_mm, material, "
                                               "thickness_mm) VALUES (?,?,?,?){}",
                                               tail));
    st.bind(1, a.name);
    st.bind(2, a.D_mm);
    st.bind(3, a.material);
    bind_opt(st, 4, a.thickness_mm);
    st.exec();
}

void insert_silo(Database& db, const Silo& s, const char* tail) {
    SQLite::Statement st(
        db.sql(),
        fmt::format("INSERT INTO silos (name, diameter_mm, material) VALUES (?,?,?){}", tail));
    st.bind(1, s.name);
    st.bind(2, s.diameter_mm);
    st.bind(3, s.material);
    st.exec();
}

constexpr const char* on_name_conflict = " ON CONFLICT(name) DO NOTHING";

}  // namespace

std::int64_t add_grain(Database& db, const Grain& g) {
    check_grain(g);
    require_unused_elsewhere(db, "grains", g.name);
    if (name_exists(db, "grains", g.name))
        throw BadInput(fmt::format("a grain batch named '{}' exists already", g.name));
    insert_grain(db, g, "");
    return db.sql().getLastInsertRowid();
}

std::int64_t add_aperture(Database& db, const Aperture& a) {
    check_aperture(a);
    require_unused_elsewhere(db, "apertures", a.name);
    if (name_exists(db, "apertures", a.name))
        throw BadInput(fmt::format("an aperture named '{}' exists already", a.name));
    insert_aperture(db, a, "");
    return db.sql().getLastInsertRowid();
}

std::int64_t add_silo(Database& db, const Silo& s) {
    check_silo(s);
    require_unused_elsewhere(db, "silos", s.name);
    if (name_exists(db, "silos", s.name))
        throw BadInput(fmt::format("a silo named '{}' exists already", s.name));
    insert_silo(db, s, "");
    return db.sql().getLastInsertRowid();
}

Grain ensure_grain(Database& db, const Grain& g) {
    check_grain(g);
    require_unused_elsewhere(db, "grains", g.name);
    insert_grain(db, g, on_name_conflict);
    return find_grain(db, g.name);
}

Aperture ensure_aperture(Database& db, const Aperture& a) {
    check_aperture(a);
    require_unused_elsewhere(db, "apertures", a.name);
    insert_aperture(db, a, on_name_conflict);
    return find_aperture(db, a.name);
}

Silo ensure_silo(Database& db, const Silo& s) {
    check_silo(s);
    require_unused_elsewhere(db, "silos", s.name);
    insert_silo(db, s, on_name_conflict);
    return find_silo(db, s.name);
}

std::int64_t ensure_balance(Database& db, const std::string& model, const std::string& serial,
                            std::optional<double> capacity_g, std::optional<double> readability_g) {
    SQLite::Statement st(db.sql(),
                         "INSERT INTO balances (model, serial, capacity_g, readability_g) VALUES "
                         "(?,?,?,?) ON CONFLICT(model, serial) DO NOTHING");
    st.bind(1, model);
    st.bind(2, serial);
    bind_opt(st, 3, capacity_g);
    bind_opt(st, 4, readability_g);
    st.exec();
    SQLite::Statement q(db.sql(), "SELECT id FROM balances WHERE model = ? AND serial = ?");
    q.bind(1, model);
    q.bind(2, serial);
    q.executeStep();
    return q.getColumn(0).getInt64();
}

std::vector<Grain> list_grains(const Database& db) {
    std::vector<Grain> out;
    SQLite::Statement q(
        db.sql(),
        "SELECT id, name, coalesce(material,''), d_mm, d_std_mm, rho_kg_m3, phi_cyl "
        "FROM grains ORDER BY d_mm, name");
    while (q.executeStep())
        out.push_back({q.getColumn(0).getInt64(), q.getColumn(1).getString(),
                       q.getColumn(2).getString(), q.getColumn(3).getDouble(), column_opt(q, 4),
                       column_opt(q, 5), column_opt(q, 6)});
    return out;
}

std::vector<Aperture> list_apertures(const Database& db) {
    std::vector<Aperture> out;
    SQLite::Statement q(db.sql(),
                        "SELECT id, name, coalesce(material,''), D_mm, thickness_mm FROM apertures "
                        "ORDER BY D_mm, name");
    while (q.executeStep())
        out.push_back({q.getColumn(0).getInt64(), q.getColumn(1).getString(),
                       q.getColumn(2).getString(), q.getColumn(3).getDouble(), column_opt(q, 4)});
    return out;
}

std::vector<Silo> list_silos(const Database& db) {
    std::vector<Silo> out;
    SQLite::Statement q(
        db.sql(), "SELECT id, name, coalesce(material,''), diameter_mm FROM silos ORDER BY name");
    while (q.executeStep())
        out.push_back({q.getColumn(0).getInt64(), q.getColumn(1).getString(),
                       q.getColumn(2).getString(), q.getColumn(3).getDouble()});
    return out;
}

namespace {
// `kind` is the `catalog` subcommand that adds one: grain, aperture or silo.
std::string names_of(const auto& items, const char* kind) {
    std::string s;
    for (const auto& i : items) {
        if (!s.empty()) s += ", ";
        s += i.name;
        if (s.size() > 200) {
            s += ", ...";
            break;
        }
    }
    if (s.empty())
        return fmt::format(
            "none: load the paper's with `siloflux catalog load-paper`, or add one with "
            "`siloflux catalog {} NAME ...` (see `siloflux catalog {} --help`)",
            kind, kind);
    return s;
}
}  // namespace

Grain find_grain(const Database& db, const std::string& name) {
    auto all = list_grains(db);
    for (auto& g : all)
        if (g.name == name) return g;
    throw BadInput(fmt::format("unknown grain '{}' (known: {})", name, names_of(all, "grain")));
}

Aperture find_aperture(const Database& db, const std::string& key) {
    auto all = list_apertures(db);
    for (auto& a : all)
        if (a.name == key) return a;
    double D = 0;
    auto [p, ec] = std::from_chars(key.data(), key.data() + key.size(), D);
    if (ec == std::errc{} && p == key.data() + key.size()) {
        std::vector<Aperture> hits;
        for (auto& a : all)
            if (std::abs(a.D_mm - D) < 1e-9) hits.push_back(a);
        if (hits.size() == 1) return hits.front();
        if (hits.size() > 1)
            throw BadInput(fmt::format("aperture D = {} mm is ambiguous: name one of {}", key,
                                       names_of(hits, "aperture")));
    }
    throw BadInput(
        fmt::format("unknown aperture '{}' (known: {})", key, names_of(all, "aperture")));
}

void check_fit(const Database& db, std::optional<std::int64_t> grain_id,
               std::optional<std::int64_t> aperture_id, std::optional<std::int64_t> silo_id) {
    auto by_id = [](auto all, std::optional<std::int64_t> id) {
        std::optional<typename decltype(all)::value_type> hit;
        if (id)
            for (auto& e : all)
                if (e.id == *id) hit = e;
        return hit;
    };
    const auto g = by_id(list_grains(db), grain_id);
    const auto a = by_id(list_apertures(db), aperture_id);
    const auto s = by_id(list_silos(db), silo_id);
    if (g && a && !(a->D_mm > g->d_mm))
        throw BadInput(fmt::format(
            "aperture {} (D = {:g} mm) is no wider than grain {} (d = {:g} mm): D/d = {:.2f}, "
            "and no grain can pass; D/d must be more than 1",
            a->name, a->D_mm, g->name, g->d_mm, a->D_mm / g->d_mm));
    if (a && s && !(a->D_mm < s->diameter_mm))
        throw BadInput(
            fmt::format("aperture {} (D = {:g} mm) is not smaller than silo {} ({:g} mm)", a->name,
                        a->D_mm, s->name, s->diameter_mm));
}

Silo find_silo(const Database& db, const std::string& name) {
    auto all = list_silos(db);
    for (auto& s : all)
        if (s.name == name) return s;
    throw BadInput(fmt::format("unknown silo '{}' (known: {})", name, names_of(all, "silo")));
}

int load_paper_catalog(Database& db) {
    // Supplement, Table S1: glass spheres (Sigmund Lindner), d, its std. deviation, rho_g, phi_cyl.
    const Grain grains[] = {
        {0, "glass-0.26", "glass", 0.26, 0.03, 2520, 0.61},
        {0, "glass-0.55", "glass", 0.55, 0.06, 2500, 0.60},
        {0, "glass-1.15", "glass", 1.15, 0.12, 2540, 0.60},
        {0, "glass-2.10", "glass", 2.10, 0.21, 2560, 0.61},
        {0, "glass-4.25", "glass", 4.25, 0.40, 2510, 0.60},
    };
    // Supplement, Table S2: apertures, material, thickness (mm).
    struct A {
        double D;
        const char* material;
        double thickness;
    };
    const A apertures[] = {
        {2.0, "PMMA", 2.8},   {2.5, "steel", 1.6},  {3.3, "steel", 1.5},  {4.0, "steel", 1.4},
        {4.7, "steel", 1.5},  {5.0, "PMMA", 6.0},   {5.6, "steel", 1.5},  {6.7, "resin", 5.5},
        {7.2, "steel", 1.6},  {8.0, "steel", 6.2},  {8.7, "steel", 1.5},  {9.5, "steel", 2.7},
        {10.0, "PMMA", 6.0},  {11.0, "PMMA", 3.1},  {11.0, "steel", 6.3}, {11.9, "steel", 3.0},
        {12.7, "steel", 6.3}, {14.3, "steel", 6.2}, {16.0, "PMMA", 3.1},  {17.5, "steel", 6.4},
        {18.5, "PMMA", 3.1},  {20.0, "PMMA", 6.0},  {21.0, "steel", 6.2}, {22.0, "PMMA", 3.1},
        {24.0, "steel", 6.3}, {25.5, "PMMA", 3.1},  {27.0, "steel", 6.2}, {30.0, "PMMA", 6.0},
        {33.4, "steel", 6.3}, {35.0, "resin", 5.5}, {42.0, "PMMA", 6.0},  {50.0, "PMMA", 6.0},
        {60.0, "PMMA", 6.0},  {70.0, "PMMA", 6.0},
    };
    // Supplement, S.I: a stainless-steel silo of 10.2 cm and PMMA silos of 10 and 20 cm.
    const Silo silos[] = {
        {0, "steel-102", "stainless steel", 102.0},
        {0, "pmma-100", "PMMA", 100.0},
        {0, "pmma-200", "PMMA", 200.0},
    };
    SQLite::Transaction tx(db.sql(), SQLite::TransactionBehavior::IMMEDIATE);
    int added = 0;
    for (const auto& g : grains)
        if (!name_exists(db, "grains", g.name)) add_grain(db, g), ++added;
    for (const auto& a : apertures) {
        int same_D = 0;
        for (const auto& b : apertures) same_D += std::abs(b.D - a.D) < 1e-9 ? 1 : 0;
        std::string name =
            same_D > 1 ? fmt::format("D{:.1f}-{}", a.D, a.material) : fmt::format("D{:.1f}", a.D);
        if (!name_exists(db, "apertures", name))
            add_aperture(db, {0, name, a.material, a.D, a.thickness}), ++added;
    }
    for (const auto& s : silos)
        if (!name_exists(db, "silos", s.name)) add_silo(db, s), ++added;
    tx.commit();
    return added;
}

}  // namespace siloflux::db
