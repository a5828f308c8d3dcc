#include "db/database.hpp"

#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <SQLiteCpp/Transaction.h>
#include <fmt/format.h>

#include <fcntl.h>
#include <stdio.h>
#include <sys/stat.h>
#include <sys/vfs.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <random>
#include <string_view>

namespace siloflux::db {

namespace schema {
extern const std::array<std::string_view, 5> migrations;
}

namespace fs = std::filesystem;

int recover_interrupted(Database& db);  // trials.cpp

namespace {
// The write-ahead log and its shared memory, when this process made them, take the database's
// group and mode: SQLite gives them the mode but the maker's group, and in a shared folder
// without the setgid bit a colleague then could not write them. Best effort: a group this user
// is not in is left as it is.
void match_side_files(const std::string& path) {
    struct stat db {};
    if (::stat(path.c_str(), &db) != 0) return;
    for (const char* suffix : {"-wal", "-shm"}) {
        const std::string side = path + suffix;
        struct stat st {};
        if (::stat(side.c_str(), &st) != 0 || st.st_uid != ::geteuid()) continue;
        if (st.st_gid != db.st_gid) (void)::chown(side.c_str(), static_cast<uid_t>(-1), db.st_gid);
        const mode_t want = db.st_mode & 0666;
        if ((st.st_mode & 0777) != want) (void)::chmod(side.c_str(), want);
    }
}

// This process's umask, read where it does not change it (umask() would, for a moment, for
// every thread); 022 if it cannot be read.
mode_t process_umask() {
    std::ifstream status("/proc/self/status");
    for (std::string line; std::getline(status, line);)
        if (line.rfind("Umask:", 0) == 0)
            return static_cast<mode_t>(std::stoul(line.substr(6), nullptr, 8));
    return 022;
}

// A file name for an SQLite URI: '%', '?' and '#' escaped.
std::string uri_path(const std::string& path) {
    std::string out;
    for (char c : path) {
        if (c == '%' || c == '?' || c == '#')
            out += fmt::format("%{:02X}", static_cast<unsigned char>(c));
        else
            out += c;
    }
    return out;
}
}  // namespace

int Database::current_schema_version() { return static_cast<int>(schema::migrations.size()); }

Database::~Database() = default;
Database::Database(Database&&) noexcept = default;
Database& Database::operator=(Database&&) noexcept = default;

namespace {
std::atomic<bool> network_fs_allowed{false};
}  // namespace

std::optional<std::string> network_filesystem_name(long f_type) {
    switch (static_cast<unsigned long>(f_type) & 0xffffffffUL) {
        case 0x6969UL:
            return "NFS";
        case 0x517BUL:
            return "SMB";
        case 0xFF534D42UL:
            return "CIFS/SMB";
        case 0xFE534D42UL:
            return "SMB2";
        case 0x65735546UL:
            return "FUSE (sshfs, a network drive or a cloud folder)";
        case 0x5346414FUL:
            return "AFS";
        case 0x01021997UL:
            return "9p";
        case 0x00C36400UL:
            return "Ceph";
        case 0x0BD00BD0UL:
            return "Lustre";
        case 0x01161970UL:
            return "GFS2";
        case 0x7461636FUL:
            return "OCFS2";
        case 0x73757245UL:
            return "Coda";
        case 0x564CUL:
            return "NCP";
        default:
            return std::nullopt;
    }
}

std::optional<std::string> network_filesystem_of(const std::string& path) {
    struct statfs st {};
    if (::statfs(path.c_str(), &st) != 0) return std::nullopt;  // (its absence is said elsewhere)
    return network_filesystem_name(static_cast<long>(st.f_type));
}

void allow_network_filesystem(bool allowed) { network_fs_allowed = allowed; }

Database::Database(const std::string& path, OpenMode mode, Durability durability) : path_(path) {
    std::error_code ec;
    const bool in_memory = path == ":memory:";
    bool exists = in_memory || fs::exists(path, ec);
    const bool read_only = mode == OpenMode::read_only;
    if (!exists && mode != OpenMode::create)
        throw BadInput(
            fmt::format("no siloflux database at {} (give --db FILE, or record a trial "
                        "first)",
                        path));
    if (exists && fs::is_directory(path, ec))
        throw BadInput(fmt::format("{} is a directory, not a siloflux database", path));
    // Where this process may not write: the file itself, or its folder (the WAL and its shared
    // memory are made beside the file).
    auto folder = fs::path(path).parent_path();
    if (folder.empty()) folder = ".";
    const bool folder_writable = in_memory || ::access(folder.c_str(), W_OK) == 0;
    // Writing over a network filesystem: refused unless allowed, with the way out.
    if (!in_memory && !read_only && !network_fs_allowed)
        if (auto net = network_filesystem_of(exists ? path : folder.string()))
            throw BadInput(fmt::format(
                "{} lies on a network filesystem ({}): SQLite's locking is not reliable there, "
                "and two PCs writing one database can corrupt it (sqlite.org/useovernet.html). "
                "Give each rig PC a database on its own disk and bring them together with "
                "`siloflux sync RIG.db --into LAB.db`; or add --allow-network-fs to write "
                "there anyway, at your own risk",
                path, *net));
    const bool file_writable = in_memory || !exists || ::access(path.c_str(), W_OK) == 0;
    if (!in_memory && !read_only && exists && (!folder_writable || !file_writable))
        throw BadInput(fmt::format(
            "{} is read-only here ({} may not be written): commands that only read work on it "
            "(trials list/show/export, analyze --no-store, report, serve); recording or storing "
            "needs a writable copy",
            path, file_writable ? "its folder " + folder.string() : std::string("the file")));
    if (!in_memory && !read_only && !exists && !folder_writable && fs::exists(folder, ec))
        throw BadInput(fmt::format("cannot create {}: its folder {} may not be written", path,
                                   folder.string()));
    if (read_only && !in_memory && (!folder_writable || !file_writable)) {
        // No shared memory can be made, or none should be: side files made by a reader that may
        // not write the database would be the reader's, and the owner could write them no more.
        // Immutable, unless a write-ahead log was left here (by the owner, with its memory).
        std::error_code e2;
        const auto wal = fs::file_size(path + "-wal", e2);
        const bool wal_left = !e2 && wal > 0;
        const bool shm_there = fs::exists(path + "-shm", e2);
        if (wal_left && !shm_there)
            throw BadInput(fmt::format(
                "{} has a write-ahead log ({}-wal) that cannot be read without its "
                "shared-memory file, which this user may not make (the {} is not writable "
                "here): copy the files to a writable folder, or ask the owner to open it once",
                path, path, folder_writable ? "database" : "folder"));
        immutable_ = !wal_left;
    }
    if (!exists) {
        auto parent = fs::path(path).parent_path();
        // Folders are made for the default database only: a mistyped --db is refused, never a
        // new database in new folders.
        if (!parent.empty() && !fs::is_directory(parent, ec) && path != default_database_path())
            throw BadInput(fmt::format(
                "no folder {} for the database {}: siloflux makes no folders for --db (a "
                "mistyped path would be a new, empty database); create it first if it is meant",
                parent.string(), path));
        if (!parent.empty()) {
            fs::create_directories(parent, ec);
            if (ec)
                throw BadInput(fmt::format("cannot create the folder {} for the database: {}",
                                           parent.string(), ec.message()));
        }
        create_complete(path);
    }
    try {
        if (immutable_)
            db_ = std::make_unique<SQLite::Database>("file:" + uri_path(path) + "?immutable=1",
                                                     SQLite::OPEN_READONLY | SQLite::OPEN_URI);
        else
            db_ = std::make_unique<SQLite::Database>(
                path, read_only   ? SQLite::OPEN_READONLY
                      : in_memory ? SQLite::OPEN_READWRITE | SQLite::OPEN_CREATE
                                  : SQLite::OPEN_READWRITE);
        db_->setBusyTimeout(busy_timeout_ms);
        // Reading the schema is the first access: a file that is not SQLite fails here.
        // One read transaction: an older file being upgraded by another process is seen before
        // or after that commit, never half-way.
        db_->exec("BEGIN");
        int app = db_->execAndGet("PRAGMA application_id").getInt();
        int version = db_->execAndGet("PRAGMA user_version").getInt();
        int tables = db_->execAndGet("SELECT count(*) FROM sqlite_master").getInt();
        db_->exec("COMMIT");
        if (!in_memory && !immutable_) match_side_files(path);
        if (app != application_id && !(app == 0 && version == 0 && tables == 0))
            throw BadInput(fmt::format("{} is an SQLite file but not a siloflux database", path));
        // An empty file (0 bytes, or SQLite's with nothing in it) becomes a database only for a
        // command that creates one: a command that reads, or changes a trial, writes nothing.
        if (!in_memory && mode != OpenMode::create && app == 0 && version == 0 && tables == 0)
            throw BadInput(fmt::format(
                "{} is empty, not a siloflux database yet: nothing was written to it (a "
                "command that records trials makes it one)",
                path));
        if (version > current_schema_version())
            throw BadInput(fmt::format(
                "{} has schema version {}, made by a newer siloflux; this one reads up to {}", path,
                version, current_schema_version()));
        if (read_only) {
            if (version < current_schema_version())
                throw OlderSchema(fmt::format(
                    "{} has schema version {}; this siloflux reads {}: upgrade it once with a "
                    "command that writes (e.g. `siloflux catalog list --db {}` where the file "
                    "may be written)",
                    path, version, current_schema_version(), path));
            return;
        }
        db_->exec("PRAGMA journal_mode=WAL");
        db_->exec(durability == Durability::full ? "PRAGMA synchronous=FULL"
                                                 : "PRAGMA synchronous=NORMAL");
        db_->exec("PRAGMA foreign_keys=ON");
        if (version < current_schema_version()) migrate(*db_);
        if (!in_memory) recover_interrupted(*this);
    } catch (const SQLite::Exception& e) {
        throw BadInput(fmt::format("cannot use {} as a siloflux database: {}", path, e.what()));
    }
}

// A new database is built whole in a file of its own, then put in place under its name by a
// rename that never replaces. So a process that opens the name sees either no file or a
// complete database in WAL mode, never one half created, however many processes race to
// create it (two campaign runs, a reader polling for the file). Whoever loses the race uses
// the winner's database and removes its own.
void Database::create_complete(const std::string& path) {
    const std::string tmp = fmt::format("{}.creating-{}-{}", path, ::getpid(), new_uid());
    auto remove_tmp = [&] {
        std::error_code ec;
        for (const char* suffix : {"", "-wal", "-shm", "-journal"}) fs::remove(tmp + suffix, ec);
    };
    try {
        SQLite::Database fresh(tmp, SQLite::OPEN_READWRITE | SQLite::OPEN_CREATE);
        fresh.exec("PRAGMA journal_mode=WAL");
        fresh.exec("PRAGMA synchronous=FULL");
        migrate(fresh);
    } catch (const SQLite::Exception& e) {  // closed (and its WAL folded in) before the rename
        remove_tmp();
        throw BadInput(fmt::format("cannot create the database {}: {}", path, e.what()));
    }
    // SQLite makes the file rw-r--r-- whatever the umask: it takes the mode a new file of this
    // user's would have (0666 less the umask), so that under `umask 002` in a group's folder the
    // group may record into it too (docs/database.md).
    (void)::chmod(tmp.c_str(), 0666 & ~process_umask());
    if (::renameat2(AT_FDCWD, tmp.c_str(), AT_FDCWD, path.c_str(), RENAME_NOREPLACE) != 0) {
        int err = errno;
        if (err == EINVAL || err == ENOSYS)  // a file system without it: a hard link does the same
            err = ::link(tmp.c_str(), path.c_str()) == 0 ? 0 : errno;
        if (err == EPERM || err == EOPNOTSUPP) {  // no hard links either (FAT)
            std::error_code ec;  // a plain rename: only a creator racing in this instant can lose
            err = fs::exists(path, ec)                       ? EEXIST
                  : ::rename(tmp.c_str(), path.c_str()) == 0 ? 0
                                                             : errno;
        }
        remove_tmp();
        if (err != 0 && err != EEXIST)
            throw BadInput(
                fmt::format("cannot create the database {}: {}", path, std::strerror(err)));
    }
}

void Database::migrate(SQLite::Database& db) {
    SQLite::Transaction tx(db, SQLite::TransactionBehavior::IMMEDIATE);
    int version = db.execAndGet("PRAGMA user_version").getInt();  // re-read under the lock
    for (int v = version; v < current_schema_version(); ++v) {
        db.exec(std::string(schema::migrations[static_cast<std::size_t>(v)]));
        db.exec(fmt::format("PRAGMA user_version={}", v + 1));
    }
    db.exec(fmt::format("PRAGMA application_id={}", application_id));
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
    return fmt::format("{:04}-{:02}-{:02}T{:02}:{:02}:{:02}.{:03}Z", tm.tm_year + 1900,
                       tm.tm_mon + 1, tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec, ms);
}

std::string utc_now_iso() { return utc_iso(unix_now_s()); }

std::string new_uid() {
    static thread_local std::mt19937_64 rng{
        std::random_device{}() ^
        static_cast<std::uint64_t>(std::chrono::steady_clock::now().time_since_epoch().count())};
    std::uint64_t a = rng(), b = rng();
    a = (a & 0xFFFFFFFFFFFF0FFFULL) | 0x0000000000004000ULL;  // version 4
    b = (b & 0x3FFFFFFFFFFFFFFFULL) | 0x8000000000000000ULL;  // RFC 4122 variant
    return fmt::format("{:08x}-{:04x}-{:04x}-{:04x}-{:012x}", a >> 32, (a >> 16) & 0xFFFF,
                       a & 0xFFFF, b >> 48, b & 0xFFFFFFFFFFFFULL);
}

}  // namespace siloflux::db
