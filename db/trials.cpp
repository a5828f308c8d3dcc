#include "db/trials.hpp"

#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <SQLiteCpp/Transaction.h>
#include <fmt/format.h>
#include <signal.h>
#include <sqlite3.h>
#include <unistd.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <tuple>

#include "config.hpp"
#include "db/bind.hpp"
#include "db/catalog.hpp"

namespace siloflux::db {

namespace {

std::string host_name() {
    char buf[256] = {};
    if (::gethostname(buf, sizeof buf - 1) != 0) return "unknown";
    return buf;
}

// The kernel's start time of a process (field 22 of /proc/PID/stat): with the pid it names one
// process even after the pid is reused.
std::string process_start(long pid) {
    std::ifstream f(fmt::format("/proc/{}/stat", pid));
    std::string s;
    if (!std::getline(f, s)) return {};
    auto close = s.rfind(')');
    if (close == std::string::npos) return {};
    std::istringstream rest(s.substr(close + 2));
    std::string field;
    for (int i = 3; i <= 22 && (rest >> field); ++i)
        if (i == 22) return field;
    return {};
}

bool recorder_alive(long pid, const std::string& pid_start) {
    if (pid <= 0) return false;
    if (::kill(static_cast<pid_t>(pid), 0) != 0 && errno != EPERM) return false;
    return process_start(pid) == pid_start;
}

using detail::bind_opt;

void bind_text_or_null(SQLite::Statement& st, int i, const std::string& s) {
    if (s.empty())
        st.bind(i);
    else
        st.bind(i, s);
}

}  // namespace

const char* to_string(CopyKind k) {
    switch (k) {
        case CopyKind::replay:
            return "replay";
        case CopyKind::reparse:
            return "reparse";
        case CopyKind::import:
            return "import";
    }
    return "replay";
}

std::optional<CopyKind> parse_copy_kind(std::string_view s) {
    if (s == "replay") return CopyKind::replay;
    if (s == "reparse") return CopyKind::reparse;
    if (s == "import") return CopyKind::import;
    return std::nullopt;
}

namespace {
constexpr std::array<const char*, 5> source_name = {"bench", "simulation", "replay", "liggghts",
                                                    "import"};
constexpr std::array<const char*, 5> status_name = {"recording", "complete", "aborted", "failed",
                                                    "interrupted"};
template <std::size_t n>
std::string names(const std::array<const char*, n>& all) {
    std::string out;
    for (std::size_t i = 0; i < n; ++i)
        out += std::string(i == 0 ? "" : i + 1 == n ? " or " : ", ") + all[i];
    return out;
}
}  // namespace

const char* to_string(TrialSource s) { return source_name.at(static_cast<std::size_t>(s)); }
const char* to_string(TrialStatus s) { return status_name.at(static_cast<std::size_t>(s)); }

std::optional<TrialSource> parse_source(std::string_view s) {
    for (std::size_t i = 0; i < source_name.size(); ++i)
        if (s == source_name[i]) return static_cast<TrialSource>(i);
    return std::nullopt;
}

std::optional<TrialStatus> parse_status(std::string_view s) {
    for (std::size_t i = 0; i < status_name.size(); ++i)
        if (s == status_name[i]) return static_cast<TrialStatus>(i);
    return std::nullopt;
}

void to_json(nlohmann::json& j, CopyKind k) { j = to_string(k); }
void to_json(nlohmann::json& j, TrialSource s) { j = to_string(s); }
void to_json(nlohmann::json& j, TrialStatus s) { j = to_string(s); }

std::string source_names() { return names(source_name); }
std::string status_names() { return names(status_name); }

namespace {

// A name the schema's CHECK admits, read back: anything else is a damaged file.
TrialStatus stored_status(const std::string& text) {
    if (auto st = parse_status(text)) return *st;
    throw std::runtime_error(
        fmt::format("the database holds a trial status '{}', not one of {}: is the file damaged?",
                    text, status_names()));
}

TrialSource stored_source(const std::string& text) {
    if (auto src = parse_source(text)) return *src;
    throw std::runtime_error(
        fmt::format("the database holds a trial source '{}', not one of {}: is the file damaged?",
                    text, source_names()));
}

TrialStatus derive_status(bool has_stop, const std::string& stop_status, bool has_recorder,
                          long pid, const std::string& pid_start, const std::string& host,
                          double heartbeat) {
    if (has_stop) return stored_status(stop_status);
    if (!has_recorder) return TrialStatus::interrupted;
    double age = unix_now_s() - heartbeat;
    if (host == host_name()) {
        if (!recorder_alive(pid, pid_start)) return TrialStatus::interrupted;
        return age < 6.0 * heartbeat_stale_s ? TrialStatus::recording : TrialStatus::interrupted;
    }
    return age < heartbeat_stale_s ? TrialStatus::recording : TrialStatus::interrupted;
}

const char* status_sql =
    "SELECT t.id, s.status, r.pid, r.pid_start, r.host, r.heartbeat_unix_s, "
    "s.trial_id IS NOT NULL, r.trial_id IS NOT NULL, t.uid FROM trials t "
    "LEFT JOIN trial_stops s ON s.trial_id = t.id LEFT JOIN recorders r ON r.trial_id = t.id";

TrialStatus row_status(SQLite::Statement& q, int first) {
    bool has_stop = q.getColumn(first + 5).getInt() != 0;
    bool has_rec = q.getColumn(first + 6).getInt() != 0;
    return derive_status(has_stop, q.getColumn(first).getString(), has_rec,
                         static_cast<long>(q.getColumn(first + 1).getInt64()),
                         q.getColumn(first + 2).getString(), q.getColumn(first + 3).getString(),
                         q.getColumn(first + 4).getDouble());
}

}  // namespace

struct TrialWriter::SampleInsert {
    sqlite3* db = nullptr;
    sqlite3_stmt* st = nullptr;
    explicit SampleInsert(sqlite3* handle) : db(handle) {
        int rc = sqlite3_prepare_v2(
            db,
            "INSERT INTO samples (trial_id, seq, t_s, wall_unix_s, value, unit, stable, raw) "
            "VALUES (?,?,?,?,?,?,?,?)",
            -1, &st, nullptr);
        if (rc != SQLITE_OK) throw SQLite::Exception(db, rc);
    }
    ~SampleInsert() { sqlite3_finalize(st); }
    SampleInsert(const SampleInsert&) = delete;
    SampleInsert& operator=(const SampleInsert&) = delete;
};

TrialWriter::TrialWriter(Database& db, const TrialStart& s, std::chrono::milliseconds interval)
    : db_(db), uid_(new_uid()), interval_(interval) {
    check_fit(db_, s.grain_id, s.aperture_id, s.silo_id);  // before anything is written
    recover_interrupted(db_);
    // The reserve: room kept on the database's disk for the stop record, should it fill up.
    if (!db_.path().empty() && db_.path() != ":memory:") {
        reserve_path_ = db_.path() + ".reserve-" + uid_;
        std::ofstream r(reserve_path_, std::ios::binary | std::ios::trunc);
        const std::string block(4096, '\0');
        for (int i = 0; i < 64 && r; ++i)
            r.write(block.data(), static_cast<std::streamsize>(block.size()));
        r.close();
        if (!r) {
            std::error_code ec;
            std::filesystem::remove(reserve_path_, ec);
            reserve_path_.clear();
            throw DiskFull(fmt::format(
                "cannot start a trial: less than 256 KiB free on the disk of {}", db_.path()));
        }
    }
    try {
        auto& sql = db_.sql();
        SQLite::Transaction tx(sql, SQLite::TransactionBehavior::IMMEDIATE);
        SQLite::Statement ins(
            sql,
            "INSERT INTO trials (id, uid, created_utc, source, grain_id, aperture_id, "
            "silo_id, balance_id, fill_kg, tare_g, drop_height_mm, operator, notes, "
            "temperature_c, humidity_pct, siloflux_version, command, settings_json, "
            "scenario_json, seed, parent_trial_id, copy_kind, copy_of_uid, time_scale, "
            "source_digest, copy_json) VALUES "
            // The next id after every id ever given, the deleted ones too: never reused.
            "((SELECT coalesce(max(m), 0) + 1 FROM (SELECT max(id) AS m FROM trials UNION ALL "
            "SELECT max(id) FROM deleted_trials)),"
            "?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)");
        ins.bind(1, uid_);
        ins.bind(2, s.created_utc.empty() ? utc_now_iso() : s.created_utc);
        ins.bind(3, to_string(s.source));
        bind_opt(ins, 4, s.grain_id);
        bind_opt(ins, 5, s.aperture_id);
        bind_opt(ins, 6, s.silo_id);
        bind_opt(ins, 7, s.balance_id);
        bind_opt(ins, 8, s.fill_kg);
        bind_opt(ins, 9, s.tare_g);
        bind_opt(ins, 10, s.drop_height_mm);
        bind_text_or_null(ins, 11, s.operator_name);
        bind_text_or_null(ins, 12, s.notes);
        bind_opt(ins, 13, s.temperature_c);
        bind_opt(ins, 14, s.humidity_pct);
        ins.bind(15, s.recorded_version.empty() ? std::string(version_string) : s.recorded_version);
        bind_text_or_null(ins, 16, s.command);
        ins.bind(17, s.settings_json);
        bind_text_or_null(ins, 18, s.scenario_json);
        bind_opt(ins, 19, s.seed);
        bind_opt(ins, 20, s.parent_trial_id);
        if (s.copy_kind)
            ins.bind(21, to_string(*s.copy_kind));
        else
            ins.bind(21);
        bind_text_or_null(ins, 22, s.copy_of_uid);
        bind_opt(ins, 23, s.time_scale);
        bind_text_or_null(ins, 24, s.source_digest);
        bind_text_or_null(ins, 25, s.copy_json);
        ins.exec();
        id_ = sql.getLastInsertRowid();
        SQLite::Statement rec(sql,
                              "INSERT INTO recorders (trial_id, pid, pid_start, host, "
                              "heartbeat_unix_s) VALUES (?,?,?,?,?)");
        rec.bind(1, id_);
        rec.bind(2, static_cast<std::int64_t>(::getpid()));
        rec.bind(3, process_start(::getpid()));
        rec.bind(4, host_name());
        rec.bind(5, unix_now_s());
        rec.exec();
        tx.commit();
        last_commit_ = std::chrono::steady_clock::now();

        ins_sample_ = std::make_unique<SampleInsert>(sql.getHandle());
        ins_raw_ = std::make_unique<SQLite::Statement>(
            sql, "INSERT INTO raw_lines (trial_id, t_s, kind, raw) VALUES (?,?,?,?)");
        ins_event_ = std::make_unique<SQLite::Statement>(
            sql, "INSERT INTO events (trial_id, t_s, kind, note, created_utc) VALUES (?,?,?,?,?)");
        beat_ = std::make_unique<SQLite::Statement>(
            sql, "UPDATE recorders SET heartbeat_unix_s = ? WHERE trial_id = ?");
    } catch (...) {  // no trial: no reserve left behind either
        std::error_code ec;
        if (!reserve_path_.empty()) std::filesystem::remove(reserve_path_, ec);
        throw;
    }
}

TrialWriter::~TrialWriter() {
    if (!finished_) {
        try {
            finish(
                {TrialStatus::failed, "the recorder ended without closing the trial", samples_, 0});
        } catch (...) {
            // Nothing more can be done here; the next writer marks the trial interrupted.
        }
    }
    std::error_code ec;
    if (!reserve_path_.empty()) std::filesystem::remove(reserve_path_, ec);
}

void TrialWriter::on_full(const std::string& what) {
    // Roll the batch back, give the reserve's room back for the stop record, and say so.
    tx_.reset();
    full_ = true;
    samples_ = samples_committed_;
    std::error_code ec;
    if (!reserve_path_.empty()) std::filesystem::remove(reserve_path_, ec);
    reserve_path_.clear();
    throw DiskFull(
        fmt::format("the disk holding {} is full ({}): the {} samples committed so far are kept",
                    db_.path(), what, samples_committed_));
}

void TrialWriter::begin_if_needed() {
    if (!tx_) tx_ = std::make_unique<SQLite::Transaction>(db_.sql());
}

namespace {
// A busy handler that notes when a wait began and gives up after `patience`.
struct BusyWait {
    std::chrono::steady_clock::time_point began;
    std::chrono::milliseconds patience;
    bool waited = false;
};
extern "C" int on_busy(void* arg, int tries) {
    auto* w = static_cast<BusyWait*>(arg);
    const auto now = std::chrono::steady_clock::now();
    if (tries == 0) {
        w->began = now;
        w->waited = true;
    }
    if (now - w->began >= w->patience) return 0;
    ::usleep(static_cast<useconds_t>(1000 * std::min(1 + tries, 20)));  // 1 ms, growing to 20
    return 1;
}
}  // namespace

bool TrialWriter::try_begin(std::chrono::milliseconds patience) {
    if (tx_) return true;
    sqlite3* h = db_.sql().getHandle();
    BusyWait wait{{}, patience};
    sqlite3_busy_handler(h, on_busy, &wait);
    bool begun = false;
    try {
        tx_ = std::make_unique<SQLite::Transaction>(db_.sql(),
                                                    SQLite::TransactionBehavior::IMMEDIATE);
        begun = true;
    } catch (const SQLite::Exception& e) {
        if ((e.getErrorCode() & 0xff) != SQLITE_BUSY) {
            db_.sql().setBusyTimeout(Database::busy_timeout_ms);
            throw;
        }
    }
    db_.sql().setBusyTimeout(Database::busy_timeout_ms);
    if (wait.waited) {
        const double s =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - wait.began).count();
        ++waits_.count;
        waits_.total_s += s;
        waits_.longest_s = std::max(waits_.longest_s, s);
    }
    return begun;
}

void TrialWriter::add_sample(const SampleRow& s) {
    begin_if_needed();
    // The hot path of imports and replays: the C API on the prepared statement, with no copies
    // of the strings (the row outlives the step).
    sqlite3_stmt* st = ins_sample_->st;
    sqlite3_bind_int64(st, 1, id_);
    sqlite3_bind_int64(st, 2, s.seq);
    sqlite3_bind_double(st, 3, s.t_s);
    sqlite3_bind_double(st, 4, s.wall_unix_s);
    sqlite3_bind_double(st, 5, s.value);
    sqlite3_bind_text(st, 6, s.unit.data(), static_cast<int>(s.unit.size()), SQLITE_STATIC);
    sqlite3_bind_int(st, 7, s.stable ? 1 : 0);
    sqlite3_bind_text(st, 8, s.raw.data(), static_cast<int>(s.raw.size()), SQLITE_STATIC);
    int rc = sqlite3_step(st);
    sqlite3_reset(st);
    if ((rc & 0xff) == SQLITE_FULL) on_full("a cache spill");
    if (rc != SQLITE_DONE) throw SQLite::Exception(db_.sql().getHandle(), rc);
    ++samples_;
    maybe_commit();
}

void TrialWriter::add_raw_line(double t_s, std::string_view kind, std::string_view raw) {
    begin_if_needed();
    auto& st = *ins_raw_;
    st.bind(1, id_);
    st.bind(2, t_s);
    st.bind(3, std::string(kind));
    st.bind(4, std::string(raw));
    st.exec();
    st.reset();
    maybe_commit();
}

void TrialWriter::add_event(std::optional<double> t_s, std::string_view kind,
                            std::string_view note) {
    begin_if_needed();
    auto& st = *ins_event_;
    st.bind(1, id_);
    bind_opt(st, 2, t_s);
    st.bind(3, std::string(kind));
    bind_text_or_null(st, 4, std::string(note));
    st.bind(5, utc_now_iso());
    st.exec();
    st.reset();
    maybe_commit();
}

void TrialWriter::restore_event(const EventRecord& e) {
    begin_if_needed();
    auto& st = *ins_event_;
    st.bind(1, id_);
    bind_opt(st, 2, e.t_s);
    st.bind(3, e.kind);
    bind_text_or_null(st, 4, e.note);
    st.bind(5, e.created_utc.empty() ? utc_now_iso() : e.created_utc);
    st.exec();
    st.reset();
    maybe_commit();
}

void TrialWriter::maybe_commit() {
    if (std::chrono::steady_clock::now() - last_commit_ >= interval_) commit();
}

void TrialWriter::commit() {
    begin_if_needed();
    beat_->bind(1, unix_now_s());
    beat_->bind(2, id_);
    try {
        beat_->exec();
        beat_->reset();
        tx_->commit();
    } catch (const SQLite::Exception& e) {
        beat_->reset();
        if ((e.getErrorCode() & 0xff) == SQLITE_FULL && !finished_) on_full(e.what());
        throw;
    }
    tx_.reset();
    samples_committed_ = samples_;
    last_commit_ = std::chrono::steady_clock::now();
}

void TrialWriter::finish(const TrialStop& given) {
    if (finished_) return;
    TrialStop stop = given;
    if (full_) stop.sample_count = samples_committed_;
    // The stop is always written: a lock held by another process only delays it.
    while (!try_begin(std::chrono::seconds(10))) {
    }
    SQLite::Statement st(db_.sql(),
                         "INSERT INTO trial_stops (trial_id, stopped_utc, status, reason, "
                         "sample_count, bad_line_count) VALUES (?,?,?,?,?,?)");
    st.bind(1, id_);
    st.bind(2, stop.stopped_utc.empty() ? utc_now_iso() : stop.stopped_utc);
    st.bind(3, to_string(stop.status));
    bind_text_or_null(st, 4, stop.reason);
    st.bind(5, stop.sample_count);
    st.bind(6, stop.bad_line_count);
    st.exec();
    finished_ = true;
    commit();
}

std::optional<std::int64_t> trial_recorded_by(const Database& db, long pid) {
    SQLite::Statement q(db.sql(),
                        "SELECT r.trial_id FROM recorders r LEFT JOIN trial_stops s ON "
                        "s.trial_id = r.trial_id WHERE r.pid = ? AND r.host = ? AND s.trial_id "
                        "IS NULL ORDER BY r.trial_id DESC LIMIT 1");
    q.bind(1, static_cast<std::int64_t>(pid));
    q.bind(2, host_name());
    if (!q.executeStep()) return std::nullopt;
    return q.getColumn(0).getInt64();
}

int recover_interrupted(Database& db) {
    auto& sql = db.sql();
    std::vector<std::int64_t> dead;
    std::vector<std::string> uids;
    {
        SQLite::Statement q(sql, std::string(status_sql) + " WHERE s.trial_id IS NULL");
        while (q.executeStep())
            if (row_status(q, 1) == TrialStatus::interrupted) {
                dead.push_back(q.getColumn(0).getInt64());
                uids.push_back(q.getColumn(8).getString());
            }
    }
    if (dead.empty()) return 0;
    // The dead recorders' disk-full reserves (TrialWriter) go with them.
    for (const auto& uid : uids) {
        std::error_code ec;
        if (!db.path().empty() && db.path() != ":memory:")
            std::filesystem::remove(db.path() + ".reserve-" + uid, ec);
    }
    SQLite::Transaction tx(sql, SQLite::TransactionBehavior::IMMEDIATE);
    for (auto id : dead) {
        SQLite::Statement n(sql, "SELECT count(*), max(t_s) FROM samples WHERE trial_id = ?");
        n.bind(1, id);
        n.executeStep();
        auto count = n.getColumn(0).getInt64();
        SQLite::Statement b(
            sql, "SELECT count(*) FROM raw_lines WHERE trial_id = ? AND kind = 'unknown'");
        b.bind(1, id);
        b.executeStep();
        SQLite::Statement st(
            sql,
            "INSERT OR IGNORE INTO trial_stops (trial_id, stopped_utc, status, "
            "reason, sample_count, bad_line_count) VALUES (?,?,'interrupted',?,?,?)");
        st.bind(1, id);
        st.bind(2, utc_now_iso());
        st.bind(3, "the recorder died without closing the trial (found by a later command)");
        st.bind(4, count);
        st.bind(5, b.getColumn(0).getInt64());
        st.exec();
        SQLite::Statement ev(sql,
                             "INSERT INTO events (trial_id, t_s, kind, note, created_utc) VALUES "
                             "(?, NULL, 'recovered', ?, ?)");
        ev.bind(1, id);
        ev.bind(2, fmt::format("marked interrupted; {} samples kept", count));
        ev.bind(3, utc_now_iso());
        ev.exec();
    }
    tx.commit();
    return static_cast<int>(dead.size());
}

std::string check_utc_date(std::string text, const std::string& what) {
    auto bad = [&](const char* why) {
        return BadInput(fmt::format(
            "{} '{}' is not a date ({}): give YYYY-MM-DD, or YYYY-MM-DDTHH:MM[:SS] (UTC)", what,
            text, why));
    };
    std::string s = text;
    if (!s.empty() && (s.back() == 'Z' || s.back() == 'z')) s.pop_back();
    if (s.size() > 10 && s[10] == ' ') s[10] = 'T';
    auto digits = [&](std::size_t at, std::size_t n) {
        if (at + n > s.size()) return -1;
        int v = 0;
        for (std::size_t k = at; k < at + n; ++k) {
            if (s[k] < '0' || s[k] > '9') return -1;
            v = v * 10 + (s[k] - '0');
        }
        return v;
    };
    const int y = digits(0, 4), mo = digits(5, 2), d = digits(8, 2);
    if (s.size() < 10 || y < 0 || mo < 0 || d < 0 || s[4] != '-' || s[7] != '-')
        throw bad("not YYYY-MM-DD");
    if (mo < 1 || mo > 12) throw bad("no such month");
    static const int days[] = {31, 29, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
    const bool leap = (y % 4 == 0 && y % 100 != 0) || y % 400 == 0;
    if (d < 1 || d > days[mo - 1] || (mo == 2 && d == 29 && !leap)) throw bad("no such day");
    if (s.size() == 10) return s;
    const int h = digits(11, 2), mi = digits(14, 2);
    if (s[10] != 'T' || h < 0 || mi < 0 || s.size() < 16 || s[13] != ':')
        throw bad("the time is not THH:MM");
    if (h > 23 || mi > 59) throw bad("no such time");
    if (s.size() == 16) return s;
    const int sec = digits(17, 2);
    if (s[16] != ':' || sec < 0 || sec > 59) throw bad("the seconds are not :SS");
    if (s.size() == 19) return s;
    if (s[19] != '.' || s.size() == 20 || s.size() > 29 || digits(20, s.size() - 20) < 0)
        throw bad("the fraction is not .fff");
    return s;
}

std::vector<TrialSummary> list_trials(const Database& db, const TrialFilter& given) {
    TrialFilter f = given;
    if (f.since_utc) f.since_utc = check_utc_date(*f.since_utc, "since");
    if (f.until_utc) f.until_utc = check_utc_date(*f.until_utc, "until");
    if (f.grain) find_grain(db, *f.grain);  // an unknown grain is named, not taken for "none"
    std::string sql =
        "SELECT t.id, s.status, r.pid, r.pid_start, r.host, r.heartbeat_unix_s, "
        "s.trial_id IS NOT NULL, r.trial_id IS NOT NULL, "
        "t.uid, t.source, t.created_utc, g.name, g.d_mm, a.name, a.D_mm, t.fill_kg, "
        "(SELECT count(*) FROM samples x WHERE x.trial_id = t.id), "
        "coalesce(s.bad_line_count, (SELECT count(*) FROM raw_lines y WHERE y.trial_id = t.id "
        "AND y.kind = 'unknown')), e.trial_id IS NOT NULL, e.reason, s.reason, g.rho_kg_m3, "
        "g.phi_cyl, coalesce(si.name, ''), coalesce(t.operator, ''), coalesce(t.notes, ''), "
        "t.parent_trial_id, coalesce(t.copy_kind, ''), coalesce(t.copy_of_uid, ''), t.time_scale "
        "FROM trials t LEFT JOIN trial_stops s ON s.trial_id = t.id "
        "LEFT JOIN recorders r ON r.trial_id = t.id "
        "LEFT JOIN grains g ON g.id = t.grain_id LEFT JOIN apertures a ON a.id = t.aperture_id "
        "LEFT JOIN silos si ON si.id = t.silo_id "
        "LEFT JOIN exclusions e ON e.trial_id = t.id WHERE 1=1";
    // Each clause comes with its value; they are bound in the order they were added.
    struct Bind {
        bool is_text;
        std::string text;
        double num;
    };
    std::vector<Bind> binds;
    auto add_text = [&](const char* clause, const std::string& v) {
        sql += clause;
        binds.push_back({true, v, 0});
    };
    auto add_num = [&](const char* clause, double v) {
        sql += clause;
        binds.push_back({false, {}, v});
    };
    if (f.grain) add_text(" AND g.name = ?", *f.grain);
    if (f.d_mm) {
        sql += " AND abs(g.d_mm - ?) <= max(coalesce(g.d_std_mm, 0), 0.005)";
        binds.push_back({false, {}, *f.d_mm});
    }
    if (f.D_mm) add_num(" AND abs(a.D_mm - ?) < 1e-6", *f.D_mm);
    if (f.D_min_mm) add_num(" AND a.D_mm >= ?", *f.D_min_mm);
    if (f.D_max_mm) add_num(" AND a.D_mm <= ?", *f.D_max_mm);
    if (f.ratio_min) add_num(" AND a.D_mm / g.d_mm >= ?", *f.ratio_min);
    if (f.ratio_max) add_num(" AND a.D_mm / g.d_mm <= ?", *f.ratio_max);
    if (f.since_utc) add_text(" AND t.created_utc >= ?", *f.since_utc);
    if (f.until_utc) add_text(" AND t.created_utc < ?", *f.until_utc);
    if (f.source) add_text(" AND t.source = ?", to_string(*f.source));
    if (f.id) {
        sql += " AND t.id = ?";
        binds.push_back({false, {}, static_cast<double>(*f.id)});
    }
    if (f.excluded_only) sql += " AND e.trial_id IS NOT NULL";
    if (!f.include_excluded) sql += " AND e.trial_id IS NULL";
    sql += " ORDER BY t.id";
    SQLite::Statement q(db.sql(), sql);
    for (std::size_t i = 0; i < binds.size(); ++i) {
        int k = static_cast<int>(i) + 1;
        if (binds[i].is_text)
            q.bind(k, binds[i].text);
        else
            q.bind(k, binds[i].num);
    }
    auto opt = [&](int c) -> std::optional<double> {
        if (q.getColumn(c).isNull()) return std::nullopt;
        return q.getColumn(c).getDouble();
    };
    std::vector<TrialSummary> out;
    while (q.executeStep()) {
        TrialSummary t;
        t.id = q.getColumn(0).getInt64();
        t.status = row_status(q, 1);
        if (f.status && t.status != *f.status) continue;
        t.uid = q.getColumn(8).getString();
        t.source = stored_source(q.getColumn(9).getString());
        t.created_utc = q.getColumn(10).getString();
        t.grain = q.getColumn(11).getString();
        t.d_mm = opt(12);
        t.aperture = q.getColumn(13).getString();
        t.D_mm = opt(14);
        if (t.d_mm && t.D_mm) t.ratio = *t.D_mm / *t.d_mm;
        t.fill_kg = opt(15);
        t.samples = q.getColumn(16).getInt64();
        t.bad_lines = q.getColumn(17).getInt64();
        t.excluded = q.getColumn(18).getInt() != 0;
        t.exclusion_reason = q.getColumn(19).getString();
        t.reason = q.getColumn(20).getString();
        t.rho_kg_m3 = opt(21);
        t.phi_cyl = opt(22);
        t.silo = q.getColumn(23).getString();
        t.operator_name = q.getColumn(24).getString();
        t.notes = q.getColumn(25).getString();
        if (!q.getColumn(26).isNull()) t.parent_trial_id = q.getColumn(26).getInt64();
        t.copy_kind = parse_copy_kind(q.getColumn(27).getString());
        t.copy_of_uid = q.getColumn(28).getString();
        t.time_scale = opt(29);
        out.push_back(std::move(t));
    }
    return out;
}

TrialStart load_trial_start(const Database& db, std::int64_t id) {
    SQLite::Statement q(
        db.sql(),
        "SELECT source, grain_id, aperture_id, silo_id, balance_id, parent_trial_id, "
        "seed, fill_kg, tare_g, drop_height_mm, temperature_c, humidity_pct, "
        "coalesce(operator,''), coalesce(notes,''), coalesce(command,''), "
        "coalesce(settings_json,'{}'), coalesce(scenario_json,''), "
        "coalesce(copy_kind,''), coalesce(copy_of_uid,''), time_scale "
        "FROM trials WHERE id = ?");
    q.bind(1, id);
    if (!q.executeStep()) throw NotFound(fmt::format("no trial {} in {}", id, db.path()));
    auto oid = [&](int c) -> std::optional<std::int64_t> {
        if (q.getColumn(c).isNull()) return std::nullopt;
        return q.getColumn(c).getInt64();
    };
    auto od = [&](int c) -> std::optional<double> {
        if (q.getColumn(c).isNull()) return std::nullopt;
        return q.getColumn(c).getDouble();
    };
    TrialStart s;
    const std::string source = q.getColumn(0).getString();
    if (auto src = parse_source(source)) {
        s.source = *src;
    } else {
        throw BadInput(
            fmt::format("trial {} has the source '{}', not one of {}", id, source, source_names()));
    }
    s.grain_id = oid(1), s.aperture_id = oid(2), s.silo_id = oid(3), s.balance_id = oid(4);
    s.parent_trial_id = oid(5), s.seed = oid(6);
    s.fill_kg = od(7), s.tare_g = od(8), s.drop_height_mm = od(9), s.temperature_c = od(10);
    s.humidity_pct = od(11);
    s.operator_name = q.getColumn(12).getString();
    s.notes = q.getColumn(13).getString();
    s.command = q.getColumn(14).getString();
    s.settings_json = q.getColumn(15).getString();
    s.scenario_json = q.getColumn(16).getString();
    s.copy_kind = parse_copy_kind(q.getColumn(17).getString());
    s.copy_of_uid = q.getColumn(18).getString();
    s.time_scale = od(19);
    return s;
}

TrialDocuments load_trial_documents(const Database& db, std::int64_t id) {
    TrialDocuments d;
    d.start = load_trial_start(db, id);
    SQLite::Statement q(db.sql(),
                        "SELECT t.uid, t.created_utc, t.siloflux_version, b.model, b.serial, "
                        "b.capacity_g, b.readability_g, s.status, coalesce(s.reason, ''), "
                        "s.sample_count, s.bad_line_count, s.stopped_utc, e.reason, e.created_utc, "
                        "coalesce(t.source_digest, ''), coalesce(t.copy_json, '') "
                        "FROM trials t LEFT JOIN balances b ON b.id = t.balance_id "
                        "LEFT JOIN trial_stops s ON s.trial_id = t.id "
                        "LEFT JOIN exclusions e ON e.trial_id = t.id WHERE t.id = ?");
    q.bind(1, id);
    q.executeStep();
    auto od = [&](int c) -> std::optional<double> {
        if (q.getColumn(c).isNull()) return std::nullopt;
        return q.getColumn(c).getDouble();
    };
    d.uid = q.getColumn(0).getString();
    d.start.created_utc = q.getColumn(1).getString();
    d.start.recorded_version = q.getColumn(2).getString();
    if (!q.getColumn(3).isNull())
        d.balance =
            TrialBalance{q.getColumn(3).getString(), q.getColumn(4).getString(), od(5), od(6)};
    if (!q.getColumn(7).isNull()) {
        d.stop = TrialStop{stored_status(q.getColumn(7).getString()), q.getColumn(8).getString(),
                           q.getColumn(9).getInt64(), q.getColumn(10).getInt64(),
                           q.getColumn(11).getString()};
    }
    if (!q.getColumn(12).isNull())
        d.exclusion = TrialExclusion{q.getColumn(12).getString(), q.getColumn(13).getString()};
    d.start.source_digest = q.getColumn(14).getString();
    d.start.copy_json = q.getColumn(15).getString();
    return d;
}

std::vector<std::int64_t> trials_with_digest(const Database& db, const std::string& digest) {
    SQLite::Statement q(db.sql(), "SELECT id FROM trials WHERE source_digest = ? ORDER BY id");
    q.bind(1, digest);
    std::vector<std::int64_t> out;
    while (q.executeStep()) out.push_back(q.getColumn(0).getInt64());
    return out;
}

std::string trial_version(const Database& db, std::int64_t id) {
    SQLite::Statement q(db.sql(), "SELECT siloflux_version FROM trials WHERE id = ?");
    q.bind(1, id);
    return q.executeStep() ? q.getColumn(0).getString() : std::string();
}

std::optional<std::int64_t> trial_id_of_uid(const Database& db, const std::string& uid) {
    SQLite::Statement q(db.sql(), "SELECT id FROM trials WHERE uid = ?");
    q.bind(1, uid);
    if (!q.executeStep()) return std::nullopt;
    return q.getColumn(0).getInt64();
}

TrialSummary find_trial(const Database& db, const std::string& key) {
    std::int64_t id = -1;
    bool numeric =
        !key.empty() && key.find_first_not_of("0123456789") == std::string::npos && key.size() < 19;
    if (numeric) {
        id = std::stoll(key);
    } else {
        SQLite::Statement q(db.sql(), "SELECT id FROM trials WHERE uid = ?");
        q.bind(1, key);
        if (q.executeStep()) id = q.getColumn(0).getInt64();
    }
    if (id >= 0) {
        TrialFilter f;
        f.id = id;
        auto found = list_trials(db, f);
        if (!found.empty()) return found.front();
    }
    throw NotFound(fmt::format("no trial '{}' in {}", key, db.path()));
}

void exclude_trial(Database& db, std::int64_t id, const std::string& reason,
                   const std::string& created_utc) {
    if (reason.empty()) throw BadInput("an exclusion needs a reason (--reason)");
    auto t = find_trial(db, std::to_string(id));
    SQLite::Statement st(db.sql(),
                         "INSERT INTO exclusions (trial_id, reason, created_utc) VALUES (?,?,?) "
                         "ON CONFLICT(trial_id) DO UPDATE SET reason = excluded.reason, "
                         "created_utc = excluded.created_utc");
    st.bind(1, t.id);
    st.bind(2, reason);
    st.bind(3, created_utc.empty() ? utc_now_iso() : created_utc);
    st.exec();
}

void include_trial(Database& db, std::int64_t id) {
    auto t = find_trial(db, std::to_string(id));
    if (!t.excluded) throw BadInput(fmt::format("trial {} is not excluded", t.id));
    SQLite::Statement st(db.sql(), "DELETE FROM exclusions WHERE trial_id = ?");
    st.bind(1, t.id);
    st.exec();
}

void delete_trial(Database& db, std::int64_t id) {
    auto t = find_trial(db, std::to_string(id));
    if (t.status == TrialStatus::recording)
        throw BadInput(fmt::format("trial {} is being recorded; end it first", t.id));
    SQLite::Transaction tx(db.sql(), SQLite::TransactionBehavior::IMMEDIATE);
    for (const char* table : {"samples", "raw_lines", "events", "trial_stops", "recorders",
                              "exclusions", "analyses", "trial_pictures"}) {
        SQLite::Statement st(db.sql(), fmt::format("DELETE FROM {} WHERE trial_id = ?", table));
        st.bind(1, t.id);
        st.exec();
    }
    SQLite::Statement gone(db.sql(),
                           "INSERT INTO deleted_trials (id, uid, deleted_utc) VALUES (?,?,?)");
    gone.bind(1, t.id);
    gone.bind(2, t.uid);
    gone.bind(3, utc_now_iso());
    gone.exec();
    // Its copies keep the uid of what they copy (copy_of_uid); only the link goes.
    SQLite::Statement children(
        db.sql(), "UPDATE trials SET parent_trial_id = NULL WHERE parent_trial_id = ?");
    children.bind(1, t.id);
    children.exec();
    SQLite::Statement st(db.sql(), "DELETE FROM trials WHERE id = ?");
    st.bind(1, t.id);
    st.exec();
    tx.commit();
}

void set_plan(Database& db, std::int64_t grain_id, std::int64_t aperture_id, int repeats) {
    if (repeats < 1 || repeats > 1000)
        throw BadInput(fmt::format("repeats must be 1 to 1000, not {}", repeats));
    SQLite::Statement st(
        db.sql(),
        "INSERT INTO plan (grain_id, aperture_id, repeats) VALUES (?,?,?) "
        "ON CONFLICT(grain_id, aperture_id) DO UPDATE SET repeats = excluded.repeats");
    st.bind(1, grain_id);
    st.bind(2, aperture_id);
    st.bind(3, repeats);
    st.exec();
}

void set_plan(Database& db, std::int64_t grain_id, const std::vector<std::int64_t>& aperture_ids,
              int repeats) {
    SQLite::Transaction tx(db.sql());
    for (auto id : aperture_ids) set_plan(db, grain_id, id, repeats);
    tx.commit();
}

CaseTrials campaign_case_trials(const Database& db, TrialSource source, const std::string& campaign,
                                const std::string& case_key) {
    SQLite::Statement q(
        db.sql(),
        "SELECT t.id, EXISTS (SELECT 1 FROM analyses a WHERE a.trial_id = t.id AND a.method = "
        "'dem') "
        "FROM trials t JOIN trial_stops s ON s.trial_id = t.id "
        "WHERE t.source = ? AND s.status = 'complete' "
        "AND json_extract(t.scenario_json, '$.campaign') = ? "
        "AND json_extract(t.scenario_json, '$.case') = ? "
        "AND NOT EXISTS (SELECT 1 FROM exclusions e WHERE e.trial_id = t.id) ORDER BY t.id");
    q.bind(1, to_string(source));
    q.bind(2, campaign);
    q.bind(3, case_key);
    CaseTrials out;
    while (q.executeStep()) {
        if (q.getColumn(1).getInt() && !out.done)
            out.done = q.getColumn(0).getInt64();
        else
            out.partial.push_back(q.getColumn(0).getInt64());
    }
    return out;
}

std::vector<PlanEntry> list_plan(const Database& db) {
    std::vector<PlanEntry> out;
    SQLite::Statement q(
        db.sql(),
        "SELECT p.grain_id, p.aperture_id, g.name, a.name, g.d_mm, a.D_mm, p.repeats "
        "FROM plan p JOIN grains g ON g.id = p.grain_id "
        "JOIN apertures a ON a.id = p.aperture_id ORDER BY g.d_mm, a.D_mm");
    while (q.executeStep())
        out.push_back({q.getColumn(0).getInt64(), q.getColumn(1).getInt64(),
                       q.getColumn(2).getString(), q.getColumn(3).getString(),
                       q.getColumn(4).getDouble(), q.getColumn(5).getDouble(),
                       q.getColumn(6).getInt()});
    return out;
}

SampleSeries load_samples(const Database& db, std::int64_t trial_id) {
    // The campaign analysis reads millions of samples: the C API, and vectors sized up front.
    SampleSeries s;
    sqlite3* h = db.sql().getHandle();
    {
        SQLite::Statement n(db.sql(), "SELECT count(*) FROM samples WHERE trial_id = ?");
        n.bind(1, trial_id);
        n.executeStep();
        auto count = static_cast<std::size_t>(n.getColumn(0).getInt64());
        s.t_s.reserve(count);
        s.value.reserve(count);
        s.unit_id.reserve(count);
        s.stable.reserve(count);
    }
    sqlite3_stmt* st = nullptr;
    int rc = sqlite3_prepare_v2(
        h, "SELECT t_s, value, unit, stable FROM samples WHERE trial_id = ? ORDER BY seq", -1, &st,
        nullptr);
    if (rc != SQLITE_OK) throw SQLite::Exception(h, rc);
    sqlite3_bind_int64(st, 1, trial_id);
    std::string last_unit;
    std::uint8_t last_id = 0;
    while ((rc = sqlite3_step(st)) == SQLITE_ROW) {
        s.t_s.push_back(sqlite3_column_double(st, 0));
        s.value.push_back(sqlite3_column_double(st, 1));
        const char* u = reinterpret_cast<const char*>(sqlite3_column_text(st, 2));
        std::string_view unit = u ? u : "";
        if (s.units.empty() || unit != last_unit) {
            auto it = std::find(s.units.begin(), s.units.end(), unit);
            if (it == s.units.end()) {
                if (s.units.size() == 255) {
                    sqlite3_finalize(st);
                    throw BadInput(
                        fmt::format("trial {} has more than 255 different units", trial_id));
                }
                s.units.emplace_back(unit);
                it = s.units.end() - 1;
            }
            last_id = static_cast<std::uint8_t>(it - s.units.begin());
            last_unit = std::string(unit);
        }
        s.unit_id.push_back(last_id);
        s.stable.push_back(sqlite3_column_int(st, 3) != 0);
    }
    sqlite3_finalize(st);
    if (rc != SQLITE_DONE) throw SQLite::Exception(h, rc);
    return s;
}

SampleSnapshot load_samples_snapshot(Database& db, std::int64_t trial_id) {
    SampleSnapshot out;
    SQLite::Transaction tx(db.sql());  // one read transaction: a deferred BEGIN
    SQLite::Statement q(db.sql(), "SELECT max(seq) FROM samples WHERE trial_id = ?");
    q.bind(1, trial_id);
    if (q.executeStep() && !q.getColumn(0).isNull()) out.last_seq = q.getColumn(0).getInt64();
    out.samples = load_samples(db, trial_id);
    tx.commit();
    return out;
}

std::vector<StoredSample> samples_after(const Database& db, std::int64_t trial_id,
                                        std::int64_t after_seq, std::size_t limit) {
    SQLite::Statement q(db.sql(),
                        "SELECT seq, t_s, value, unit, wall_unix_s FROM samples WHERE trial_id = ? "
                        "AND seq > ? ORDER BY seq LIMIT ?");
    q.bind(1, trial_id);
    q.bind(2, after_seq);
    q.bind(3, static_cast<std::int64_t>(limit));
    std::vector<StoredSample> out;
    while (q.executeStep())
        out.push_back({q.getColumn(0).getInt64(), q.getColumn(1).getDouble(),
                       q.getColumn(2).getDouble(), q.getColumn(4).getDouble(),
                       q.getColumn(3).getString()});
    return out;
}

std::vector<std::pair<double, std::string>> load_trial_lines(const Database& db,
                                                             std::int64_t trial_id) {
    SQLite::Statement q(
        db.sql(),
        "SELECT t_s, raw, 0 AS k, seq FROM samples WHERE trial_id = ? UNION ALL "
        "SELECT t_s, raw, 1, rowid FROM raw_lines WHERE trial_id = ? ORDER BY 1, 3, 4");
    q.bind(1, trial_id);
    q.bind(2, trial_id);
    std::vector<std::pair<double, std::string>> out;
    while (q.executeStep())
        out.emplace_back(q.getColumn(0).getDouble(), q.getColumn(1).getString());
    return out;
}

std::vector<SampleRow> load_sample_rows(const Database& db, std::int64_t trial_id) {
    SQLite::Statement q(db.sql(),
                        "SELECT seq, t_s, wall_unix_s, value, unit, stable, raw FROM samples "
                        "WHERE trial_id = ? ORDER BY seq");
    q.bind(1, trial_id);
    std::vector<SampleRow> out;
    while (q.executeStep())
        out.push_back({q.getColumn(0).getInt64(), q.getColumn(1).getDouble(),
                       q.getColumn(2).getDouble(), q.getColumn(3).getDouble(),
                       q.getColumn(4).getString(), q.getColumn(5).getInt() != 0,
                       q.getColumn(6).getString()});
    return out;
}

std::vector<RawLineRecord> load_raw_lines(const Database& db, std::int64_t trial_id) {
    SQLite::Statement q(db.sql(),
                        "SELECT t_s, kind, raw FROM raw_lines WHERE trial_id = ? ORDER BY rowid");
    q.bind(1, trial_id);
    std::vector<RawLineRecord> out;
    while (q.executeStep())
        out.push_back(
            {q.getColumn(0).getDouble(), q.getColumn(1).getString(), q.getColumn(2).getString()});
    return out;
}

std::vector<std::string> load_sample_raw(const Database& db, std::int64_t trial_id, int n) {
    SQLite::Statement q(db.sql(),
                        "SELECT raw FROM samples WHERE trial_id = ? ORDER BY seq LIMIT ?");
    q.bind(1, trial_id);
    q.bind(2, n);
    std::vector<std::string> out;
    while (q.executeStep()) out.push_back(q.getColumn(0).getString());
    return out;
}

std::vector<EventRecord> load_events(const Database& db, std::int64_t trial_id) {
    std::vector<EventRecord> out;
    SQLite::Statement q(
        db.sql(),
        "SELECT t_s, kind, coalesce(note, ''), created_utc FROM events WHERE trial_id = ? "
        "ORDER BY id");
    q.bind(1, trial_id);
    while (q.executeStep()) {
        EventRecord e;
        if (!q.getColumn(0).isNull()) e.t_s = q.getColumn(0).getDouble();
        e.kind = q.getColumn(1).getString();
        e.note = q.getColumn(2).getString();
        e.created_utc = q.getColumn(3).getString();
        out.push_back(std::move(e));
    }
    return out;
}

}  // namespace siloflux::db
