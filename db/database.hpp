// The trial database: one SQLite file (WAL), its schema versioned by migrations.
// <sqlite3.h> stays out of this header; SQLiteCpp's RAII types do the work.
#pragma once

#include <SQLiteCpp/Database.h>

#include <memory>
#include <stdexcept>
#include <string>

namespace siloflux::db {

// A file or value that cannot be used (exit code 2): not a siloflux database, made by a newer
// siloflux, an unknown catalog entry...
class BadInput : public std::runtime_error {
  public:
    using std::runtime_error::runtime_error;
};

enum class Durability {
    full,    // synchronous=FULL: bench acquisition; a power cut loses at most the last commit
    normal,  // synchronous=NORMAL: bulk imports and replays
};

enum class OpenMode {
    existing,   // the file must exist
    create,     // create it (and its folder) if missing
    read_only,  // the file must exist and be of this schema version; nothing is ever written
};

class Database {
  public:
    // Opens (or creates) the file, checks that it is a siloflux database and upgrades an older
    // schema. Throws BadInput for a missing, foreign or newer file.
    Database(const std::string& path, OpenMode mode, Durability durability = Durability::full);

    SQLite::Database& sql() { return *db_; }
    const std::string& path() const { return path_; }
    int schema_version();

    static int current_schema_version();
    // How long a statement waits for another process's lock before it fails with SQLITE_BUSY.
    static constexpr int busy_timeout_ms = 10000;
    // 'SFLX': marks a file as a siloflux database (PRAGMA application_id).
    static constexpr int application_id = 0x53464C58;

  private:
    static void migrate(SQLite::Database& db);
    static void create_complete(const std::string& path);
    std::string path_;
    std::unique_ptr<SQLite::Database> db_;
};

// The default database when no --db is given: $SILOFLUX_DB, else
// $XDG_DATA_HOME/siloflux/siloflux.db, else ~/.local/share/siloflux/siloflux.db.
std::string default_database_path();

// Current UTC time as ISO 8601 with milliseconds, "2026-12-13T02:22:30.123Z".
std::string utc_now_iso();
std::string utc_iso(double unix_s);
double unix_now_s();
// A random RFC 4122 version-4 UUID.
std::string new_uid();

}  // namespace siloflux::db
