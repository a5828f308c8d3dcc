#include "db/database.hpp"

#include <SQLiteCpp/Statement.h>
#include <SQLiteCpp/Transaction.h>
#include <fmt/format.h>

#include <array>
#include <chrono>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <random>
#include <string_view>

namespace siloflux::db {

namespace schema {
extern const std::array<std::string_view, 2> migrations;
}

namespace fs = std::filesystem;

int Database::current_schema_version() { return static_cast<int>(schema::migrations.size()); }

Database::Database(const std::string& path, OpenMode mode, Durability durability) : path_(path) {
    std::error_code ec;
    bool exists = fs::exists(path, ec);
    const bool read_only = mode == OpenMode::read_only;
    if (!exists && mode != OpenMode::create)
        throw BadInput(fmt::format("no siloflux database at {} (give --db FILE, or record a trial "
                                   "first)",
                                   path));
    if (exists && fs::is_directory(path, ec))
        throw BadInput(fmt::format("{} is a directory, not a siloflux database", path));
    if (!exists) {
        auto parent = fs::path(path).parent_path();
        if (!parent.empty()) {
            fs::create_directories(parent, ec);
            if (ec)
                throw BadInput(
                    fmt::format("cannot create the folder {} for the database: {}", parent.string(),
                                ec.message()));
        }
    }
    try {
        db_ = std::make_unique<SQLite::Database>(
            path, read_only ? SQLite::OPEN_READONLY : SQLite::OPEN_READWRITE | SQLite::OPEN_CREATE);
        db_->setBusyTimeout(10000);
        // Reading the schema is the first access: a file that is not SQLite fails here.
        // One read transaction: a file being created by another process (schema, version and
        // id in one commit) is seen before or after that commit, never half-way.
        db_->exec("BEGIN");
        int app = db_->execAndGet("PRAGMA application_id").getInt();
        int version = db_->execAndGet("PRAGMA user_version").getInt();
        int tables = db_->execAndGet("SELECT count(*) FROM sqlite_master").getInt();
        db_->exec("COMMIT");
        if (app != application_id && !(app == 0 && version == 0 && tables == 0))
            throw BadInput(fmt::format("{} is an SQLite file but not a siloflux database", path));
        if (version > current_schema_version())
            throw BadInput(fmt::format(
                "{} has schema version {}, made by a newer siloflux; this one reads up to {}",
                path, version, current_schema_version()));
        if (read_only) {
            if (version < current_schema_version())
                throw BadInput(fmt::format("{} has schema version {}; this siloflux reads {}: upgrade it once "
                                           "with any writing command (e.g. `siloflux trials list --db {}`)",
                                           path, version, current_schema_version(), path));
            return;
        }
        db_->exec("PRAGMA journal_mode=WAL");
        db_->exec(durability == Durability::full ? "PRAGMA synchronous=FULL"
                                                 : "PRAGMA synchronous=NORMAL");
        db_->exec("PRAGMA foreign_keys=ON");
        if (version < current_schema_version()) migrate();
    } catch (const SQLite::Exception& e) {
        if (!exists) {
            db_.reset();
            fs::remove(path, ec);
        }
        throw BadInput(fmt::format("cannot use {} as a siloflux database: {}", path, e.what()));
    }
}

void Database::migrate() {
    SQLite::Transaction tx(*db_, SQLite::TransactionBehavior::IMMEDIATE);
    int version = db_->execAndGet("PRAGMA user_version").getInt();  // re-read under the lock
    for (int v = version; v < current_schema_version(); ++v) {
        db_->exec(std::string(schema::migrations[static_cast<std::size_t>(v)]));
        db_->exec(fmt::format("PRAGMA user_version={}", v + 1));
    }
    db_->exec(fmt::format("PRAGMA application_id={}", application_id));
    tx.commit();
}

int Database::schema_version() { return db_->execAndGet("PRAGMA user_version").getInt(); }

std::string default_database_path() {
    if (const char* p = std::getenv("SILOFLUX_DB"); p && *p) return p;
    if (const char* x = std::getenv("XDG_DATA_HOME"); x && *x)
        return (fs::path(x) / "siloflux" / "siloflux.db").string();
    const char* home = std::getenv("HOME");
    return (fs::path(home && *home ? home : ".") / ".local" / "share" / "siloflux" / "siloflux.db")
        .string();
}

double unix_now_s() {
    return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch())
        .count();
}

std::string utc_iso(double unix_s) {
    auto secs = static_cast<std::time_t>(unix_s);
    if (static_cast<double>(secs) > unix_s) --secs;
    int ms = static_cast<int>((unix_s - static_cast<double>(secs)) * 1000.0);
    if (ms > 999) ms = 999;
    std::tm tm{};
    gmtime_r(&secs, &tm);
    return fmt::format("{:04}-{:02}-{:02}T{:02}:{:02}:{:02}.{:03}Z", tm.tm_year + 1900, tm.tm_mon + 1,
                       tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec, ms);
}

std::string utc_now_iso() { return utc_iso(unix_now_s()); }

std::string new_uid() {
    static thread_local std::mt19937_64 rng{std::random_device{}() ^
                                            static_cast<std::uint64_t>(
                                                std::chrono::steady_clock::now()
                                                    .time_since_epoch()
                                                    .count())};
    std::uint64_t a = rng(), b = rng();
    a = (a & 0xFFFFFFFFFFFF0FFFULL) | 0x0000000000004000ULL;  // version 4
    b = (b & 0x3FFFFFFFFFFFFFFFULL) | 0x8000000000000000ULL;  // RFC 4122 variant
    return fmt::format("{:08x}-{:04x}-{:04x}-{:04x}-{:012x}", a >> 32, (a >> 16) & 0xFFFF,
                       a & 0xFFFF, b >> 48, b & 0xFFFFFFFFFFFFULL);
}

}  // namespace siloflux::db
