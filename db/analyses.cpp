#include "db/analyses.hpp"

#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>

namespace siloflux::db {

namespace {
const char* scope_name(AnalysisScope s) { return s == AnalysisScope::trial ? "trial" : "campaign"; }
}  // namespace

std::int64_t store_analysis_record(Database& db, const AnalysisRecord& r) {
    SQLite::Statement st(db.sql(),
                         "INSERT INTO analyses (scope, trial_id, method, version, params_json, "
                         "results_json, created_utc) VALUES (?, ?, ?, ?, ?, ?, ?)");
    st.bind(1, scope_name(r.scope));
    if (r.trial_id)
        st.bind(2, *r.trial_id);
    else
        st.bind(2);
    st.bind(3, r.method);
    st.bind(4, r.version);
    st.bind(5, r.params_json);
    st.bind(6, r.results_json);
    st.bind(7, r.created_utc.empty() ? utc_now_iso() : r.created_utc);
    st.exec();
    return db.sql().getLastInsertRowid();
}

namespace {
// The columns every read of a record selects, in this order, and the record they make.
constexpr const char* record_columns =
    "SELECT id, scope, trial_id, method, version, params_json, results_json, created_utc "
    "FROM analyses ";
AnalysisRecord record_of(SQLite::Statement& q) {
    AnalysisRecord r;
    r.id = q.getColumn(0).getInt64();
    r.scope =
        q.getColumn(1).getString() == "trial" ? AnalysisScope::trial : AnalysisScope::campaign;
    if (!q.getColumn(2).isNull()) r.trial_id = q.getColumn(2).getInt64();
    r.method = q.getColumn(3).getString();
    r.version = q.getColumn(4).getString();
    r.params_json = q.getColumn(5).getString();
    r.results_json = q.getColumn(6).getString();
    r.created_utc = q.getColumn(7).getString();
    return r;
}
}  // namespace

std::optional<AnalysisRecord> load_analysis_record(const Database& db, std::int64_t id,
                                                   AnalysisScope scope) {
    SQLite::Statement q(db.sql(), std::string(record_columns) + "WHERE id = ? AND scope = ?");
    q.bind(1, id);
    q.bind(2, scope_name(scope));
    if (!q.executeStep()) return std::nullopt;
    return record_of(q);
}

std::vector<AnalysisRecord> trial_analysis_records(const Database& db, std::int64_t trial_id) {
    SQLite::Statement q(db.sql(), std::string(record_columns) + "WHERE trial_id = ? ORDER BY id");
    q.bind(1, trial_id);
    std::vector<AnalysisRecord> out;
    while (q.executeStep()) out.push_back(record_of(q));
    return out;
}

}  // namespace siloflux::db
