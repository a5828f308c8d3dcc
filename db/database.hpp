// The trial database: one SQLite file (WAL), its schema versioned by migrations.
// <sqlite3.h> and SQLiteCpp's headers stay out of this header (what calls sql() includes
// <SQLiteCpp/Database.h>); SQLiteCpp's RAII types do the work.
#pragma once

#include <memory>
#include <optional>
#include <stdexcept>
#include <string>

#include "core/errors.hpp"

namespace SQLite {
class Database;
}  // namespace SQLite

namespace siloflux::db {

// A file or value that cannot be used (exit code 2): not a siloflux database, made by a newer
// siloflux, an unknown catalog entry...
class BadInput : public InputError {
  public:
    using InputError::InputError;
};

// A read-only open of a file made by an older siloflux: it must be upgraded first (by a command
// that opens it for writing).
class OlderSchema : public BadInput {
  public:
    using BadInput::BadInput;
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
    //
    // read_only: nothing is written, not even the WAL's shared memory where it cannot be made
    // or should not be: a file in a folder this process may not write (an archive, a
    // write-protected share, a USB stick), or a file it may not write (a colleague's database in
    // a shared folder, whose side files it would own and lock the colleague out of), is opened
    // immutable (SQLite's immutable=1), which is exact when no write-ahead log is left beside
    // it; one that is left there is read through its shared-memory file if that exists (the
    // owner's), else refused with the reason. immutable() then says so.
    // Side files (-wal, -shm) this process makes take the database file's group and mode, so
    // that a group-shared database stays writable by the group (docs/database.md).
    // existing, create: a file or folder that may not be written is refused with that reason;
    // the trials left without a stop by a recorder that died are recovered (recover_interrupted)
    // by this, the next command that writes.
    Database(const std::string& path, OpenMode mode, Durability durability = Durability::full);
    ~Database();
    Database(Database&&) noexcept;
    Database& operator=(Database&&) noexcept;
    bool immutable() const { return immutable_; }

    SQLite::Database& sql() { return *db_; }
    const SQLite::Database& sql() const { return *db_; }  // for the readers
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
    bool immutable_ = false;
};

// A network filesystem, by statfs's f_type (NFS, CIFS/SMB, SMB2, FUSE mounts such as sshfs, AFS,
// 9p, Ceph, Lustre...): its name, or nothing for a local one. SQLite's locking is not reliable
// over such a mount (sqlite.org/useovernet.html): a database opened for writing there is refused
// unless allowed (--allow-network-fs).
std::optional<std::string> network_filesystem_name(long f_type);
// The filesystem the path (a file or folder that exists) lies on, if it is a network one.
std::optional<std::string> network_filesystem_of(const std::string& path);
// Whether a database on a network filesystem may be opened for writing (process-wide; false
// until set).
void allow_network_filesystem(bool allowed);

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
