#include "db/merge.hpp"

#include <SQLiteCpp/SQLiteCpp.h>
#include <fmt/format.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <utility>

namespace siloflux::db {

const char* to_string(MergedTrial::State s) {
    switch (s) {
        case MergedTrial::State::inserted:
            return "inserted";
        case MergedTrial::State::identical:
            return "identical";
        case MergedTrial::State::updated:
            return "updated";
        case MergedTrial::State::skipped:
            return "skipped";
        case MergedTrial::State::refused:
            return "refused";
    }
    return "?";
}

namespace {

namespace fs = std::filesystem;

// The columns of a table (both files have this schema), without `leave_out`.
std::vector<std::string> columns(SQLite::Database& sql, const std::string& table,
                                 const std::vector<std::string>& leave_out) {
    SQLite::Statement q(sql, "SELECT name FROM pragma_table_info(?, 'main') ORDER BY cid");
    q.bind(1, table);
    std::vector<std::string> out;
    while (q.executeStep()) {
        auto c = q.getColumn(0).getString();
        if (std::find(leave_out.begin(), leave_out.end(), c) == leave_out.end()) out.push_back(c);
    }
    return out;
}

std::string join(const std::vector<std::string>& v, const std::string& prefix = "") {
    std::string s;
    for (const auto& c : v) s += (s.empty() ? "" : ", ") + prefix + c;
    return s;
}

// A catalog table: the columns that name an entry, and those that must agree.
struct CatalogTable {
    const char* table;
    const char* what;  // in messages
    std::vector<std::string> key, values;
};

const std::vector<CatalogTable>& catalog_tables() {
    static const std::vector<CatalogTable> t = {
        {"grains", "grain", {"name"}, {"material", "d_mm", "d_std_mm", "rho_kg_m3", "phi_cyl"}},
        {"apertures", "aperture", {"name"}, {"D_mm", "material", "thickness_mm"}},
        {"silos", "silo", {"name"}, {"diameter_mm", "material"}},
        {"balances", "balance", {"model", "serial"}, {"capacity_g", "readability_g"}},
    };
    return t;
}

// The source's catalog entries mapped to the target's ids, made there when missing; an entry
// the target has with other values maps to nothing, with the reason.
class CatalogMap {
  public:
    explicit CatalogMap(SQLite::Database& sql) : sql_(sql) {}

    // The target's id of the source's entry `id` of `t`; nullopt with `why` when they differ.
    std::optional<std::int64_t> map(const CatalogTable& t, std::int64_t id, std::string& why) {
        auto& cache = ids_[t.table];
        if (auto it = cache.find(id); it != cache.end()) {
            if (!it->second) why = why_[t.table][id];
            return it->second;
        }
        std::string on;
        for (const auto& k : t.key) on += (on.empty() ? "" : " AND ") + ("m." + k + " = s." + k);
        SQLite::Statement q(sql_, fmt::format("SELECT m.id FROM main.{0} m JOIN src.{0} s ON {1} "
                                              "WHERE s.id = ?",
                                              t.table, on));
        q.bind(1, id);
        std::optional<std::int64_t> out;
        if (q.executeStep()) {
            const auto mid = q.getColumn(0).getInt64();
            std::string differ;
            for (const auto& c : t.values) {
                SQLite::Statement v(
                    sql_, fmt::format("SELECT m.{0} IS s.{0}, quote(m.{0}), quote(s.{0}) FROM "
                                      "main.{1} m, src.{1} s WHERE m.id = ? AND s.id = ?",
                                      c, t.table));
                v.bind(1, mid);
                v.bind(2, id);
                v.executeStep();
                if (v.getColumn(0).getInt() == 0)
                    differ +=
                        fmt::format("{}{} {} here and {} there", differ.empty() ? "" : ", ", c,
                                    v.getColumn(1).getString(), v.getColumn(2).getString());
            }
            if (differ.empty()) {
                out = mid;
            } else {
                SQLite::Statement n(sql_, fmt::format("SELECT {} FROM src.{} WHERE id = ?",
                                                      join(t.key, ""), t.table));
                n.bind(1, id);
                n.executeStep();
                std::string name;
                for (int i = 0; i < n.getColumnCount(); ++i)
                    name += (i ? " " : "") + n.getColumn(i).getString();
                why = fmt::format("its {} {} differs between the two databases ({})", t.what, name,
                                  differ);
                why_[t.table][id] = why;
            }
        } else {
            const auto cols = columns(sql_, t.table, {"id"});
            SQLite::Statement ins(sql_, fmt::format("INSERT INTO main.{0} ({1}) SELECT {1} FROM "
                                                    "src.{0} WHERE id = ?",
                                                    t.table, join(cols)));
            ins.bind(1, id);
            ins.exec();
            out = sql_.getLastInsertRowid();
        }
        cache[id] = out;
        return out;
    }

  private:
    SQLite::Database& sql_;
    std::map<std::string, std::map<std::int64_t, std::optional<std::int64_t>>> ids_;
    std::map<std::string, std::map<std::int64_t, std::string>> why_;
};

// A trial's documents, as compared between the two files: its stop and its samples.
std::string documents(SQLite::Database& sql, const char* schema, std::int64_t id) {
    SQLite::Statement q(sql,
                        fmt::format("SELECT (SELECT quote(status) || ' ' || sample_count || ' ' || "
                                    "bad_line_count FROM {0}.trial_stops WHERE trial_id = ?1), "
                                    "(SELECT count(*) || ' ' || quote(total(t_s)) || ' ' || "
                                    "quote(total(value)) FROM {0}.samples WHERE trial_id = ?1), "
                                    "(SELECT count(*) FROM {0}.events WHERE trial_id = ?1)",
                                    schema));
    q.bind(1, id);
    q.executeStep();
    return fmt::format("stop {}; samples {}; events {}", q.getColumn(0).getString(),
                       q.getColumn(1).getString(), q.getColumn(2).getString());
}

// How many samples of the target's trial `here` and the source's `there` are not in the other,
// row for row (seq, times, value, unit, flag, raw line): a summary's sums can agree by chance.
std::int64_t samples_apart(SQLite::Database& sql, std::int64_t here, std::int64_t there) {
    const char* cols = "seq, t_s, wall_unix_s, value, unit, stable, raw";
    SQLite::Statement q(
        sql, fmt::format("SELECT (SELECT count(*) FROM (SELECT {0} FROM main.samples WHERE "
                         "trial_id = ?1 EXCEPT SELECT {0} FROM src.samples WHERE trial_id = ?2)) + "
                         "(SELECT count(*) FROM (SELECT {0} FROM src.samples WHERE trial_id = ?2 "
                         "EXCEPT SELECT {0} FROM main.samples WHERE trial_id = ?1))",
                         cols));
    q.bind(1, here);
    q.bind(2, there);
    q.executeStep();
    return q.getColumn(0).getInt64();
}

// Copies the rows of `table` of the source's trial `from` to the target's trial `to`.
void copy_rows(SQLite::Database& sql, const std::string& table, std::int64_t from,
               std::int64_t to) {
    const auto cols = columns(sql, table, {"id", "trial_id"});
    SQLite::Statement ins(
        sql, fmt::format("INSERT INTO main.{0} (trial_id, {1}) SELECT ?, {1} FROM src.{0} s "
                         "WHERE s.trial_id = ?",
                         table, join(cols)));
    ins.bind(1, to);
    ins.bind(2, from);
    ins.exec();
}

// The source's records of trial `from` that the target's `to` lacks: analyses (by method,
// version, parameters, results and time), its exclusion, its pictures (by name). Returns how
// many were added.
int add_records(SQLite::Database& sql, std::int64_t from, std::int64_t to) {
    int n = 0;
    {
        const auto cols = columns(sql, "analyses", {"id", "trial_id"});
        SQLite::Statement ins(
            sql, fmt::format("INSERT INTO main.analyses (trial_id, {0}) SELECT ?1, {0} FROM "
                             "src.analyses s WHERE s.trial_id = ?2 AND NOT EXISTS (SELECT 1 FROM "
                             "main.analyses m WHERE m.trial_id = ?1 AND m.method = s.method AND "
                             "m.version = s.version AND m.params_json = s.params_json AND "
                             "m.results_json = s.results_json AND m.created_utc = s.created_utc)",
                             join(cols)));
        ins.bind(1, to);
        ins.bind(2, from);
        n += ins.exec();
    }
    for (const char* t : {"exclusions", "trial_pictures"}) {
        const auto cols = columns(sql, t, {"trial_id"});
        const std::string same = std::string(t) == "exclusions" ? "" : " AND m.name = s.name";
        SQLite::Statement ins(
            sql, fmt::format("INSERT INTO main.{0} (trial_id, {1}) SELECT ?1, {1} FROM src.{0} s "
                             "WHERE s.trial_id = ?2 AND NOT EXISTS (SELECT 1 FROM main.{0} m "
                             "WHERE m.trial_id = ?1{2})",
                             t, join(cols), same));
        ins.bind(1, to);
        ins.bind(2, from);
        n += ins.exec();
    }
    return n;
}

struct Detach {
    SQLite::Database& sql;
    ~Detach() {
        try {
            sql.exec("DETACH DATABASE src");
        } catch (const std::exception&) {  // (a failed attach left nothing to detach)
        }
    }
};

}  // namespace

std::vector<MergedTrial> merge_trials(Database& into, const std::string& from) {
    std::error_code ec;
    if (fs::equivalent(from, into.path(), ec))
        throw BadInput(fmt::format("{} is the database it would be merged into", from));
    // A siloflux database of this schema, or refused with the reason (read-only: the source is
    // never written, not even recovered).
    { Database check(from, OpenMode::read_only); }
    auto& sql = into.sql();
    {
        SQLite::Statement att(sql, "ATTACH DATABASE ? AS src");
        att.bind(1, from);
        att.exec();
    }
    Detach detach{sql};
    std::vector<MergedTrial> out;
    SQLite::Transaction tx(sql, SQLite::TransactionBehavior::IMMEDIATE);
    CatalogMap catalog(sql);
    const auto& cat = catalog_tables();
    const auto trial_cols = columns(sql, "trials", {"id"});
    SQLite::Statement trials(sql,
                             "SELECT s.id, s.uid, s.grain_id, s.aperture_id, s.silo_id, "
                             "s.balance_id, (SELECT 1 FROM src.trial_stops WHERE trial_id = s.id), "
                             "(SELECT id FROM main.trials WHERE uid = s.uid), (SELECT deleted_utc "
                             "FROM main.deleted_trials WHERE uid = s.uid) FROM src.trials s "
                             "ORDER BY s.id");
    while (trials.executeStep()) {
        MergedTrial m;
        m.from_id = trials.getColumn(0).getInt64();
        m.uid = trials.getColumn(1).getString();
        const bool stopped = !trials.getColumn(6).isNull();
        if (!trials.getColumn(7).isNull()) m.into_id = trials.getColumn(7).getInt64();
        if (!trials.getColumn(8).isNull()) {
            m.message = fmt::format("deleted from this database on {}: not brought back",
                                    trials.getColumn(8).getString());
        } else if (!stopped) {
            m.message =
                "still being recorded there (no stop yet), or its recorder died: sync again once "
                "it ends (any siloflux command that writes to that database marks a dead "
                "recorder's trial interrupted)";
        } else if (m.into_id) {
            const auto here = documents(sql, "main", *m.into_id),
                       there = documents(sql, "src", m.from_id);
            const auto apart = here == there ? samples_apart(sql, *m.into_id, m.from_id) : 0;
            if (here != there || apart > 0) {
                m.state = MergedTrial::State::refused;
                m.message = here != there
                                ? fmt::format(
                                      "trial {} here has the same uid and other documents ({} "
                                      "here; {} there)",
                                      *m.into_id, here, there)
                                : fmt::format(
                                      "trial {} here has the same uid and other documents ({} "
                                      "sample rows differ between the two)",
                                      *m.into_id, apart);
            } else {
                m.records_added = add_records(sql, m.from_id, *m.into_id);
                m.state =
                    m.records_added ? MergedTrial::State::updated : MergedTrial::State::identical;
            }
        } else {
            // Its catalog entries, by name.
            std::vector<std::optional<std::int64_t>> ids;
            std::string why;
            bool ok = true;
            for (std::size_t k = 0; k < cat.size() && ok; ++k) {
                const auto c = trials.getColumn(static_cast<int>(2 + k));
                if (c.isNull()) {
                    ids.emplace_back();
                    continue;
                }
                auto id = catalog.map(cat[k], c.getInt64(), why);
                ok = id.has_value();
                ids.push_back(id);
            }
            if (!ok) {
                m.state = MergedTrial::State::refused;
                m.message = why;
            } else {
                // The same trial: every column as it is there, but its id (the next one here,
                // after every id ever given), its catalog ids and its parent's (by uid).
                std::vector<std::string> sel;
                for (const auto& c : trial_cols) {
                    if (c == "grain_id")
                        sel.emplace_back("?2");
                    else if (c == "aperture_id")
                        sel.emplace_back("?3");
                    else if (c == "silo_id")
                        sel.emplace_back("?4");
                    else if (c == "balance_id")
                        sel.emplace_back("?5");
                    else if (c == "parent_trial_id")
                        sel.emplace_back(
                            "(SELECT m.id FROM main.trials m JOIN src.trials p ON p.uid = m.uid "
                            "WHERE p.id = s.parent_trial_id)");
                    else
                        sel.push_back("s." + c);
                }
                SQLite::Statement ins(
                    sql, fmt::format("INSERT INTO main.trials (id, {}) SELECT (SELECT "
                                     "coalesce(max(m), 0) + 1 FROM (SELECT max(id) AS m FROM "
                                     "main.trials UNION ALL SELECT max(id) FROM "
                                     "main.deleted_trials)), {} FROM src.trials s WHERE s.id = ?1",
                                     join(trial_cols), join(sel)));
                ins.bind(1, m.from_id);
                for (int k = 0; k < 4; ++k) {
                    const auto& id = ids[static_cast<std::size_t>(k)];
                    if (id)
                        ins.bind(2 + k, *id);
                    else
                        ins.bind(2 + k);
                }
                ins.exec();
                const auto to = sql.getLastInsertRowid();
                for (const char* t : {"samples", "raw_lines", "events", "trial_stops", "exclusions",
                                      "analyses", "trial_pictures"})
                    copy_rows(sql, t, m.from_id, to);
                m.into_id = to;
                m.state = MergedTrial::State::inserted;
            }
        }
        out.push_back(std::move(m));
    }
    tx.commit();
    return out;
}

}  // namespace siloflux::db
