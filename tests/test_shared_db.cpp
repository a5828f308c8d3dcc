// A database in a folder shared by several users: a colleague who reads it never locks its
// owner out (docs/database.md, "A database shared by a group"). Two users through runuser, so
// root only; skipped elsewhere.
#include <grp.h>
#include <pwd.h>
#include <sys/stat.h>
#include <unistd.h>

#include <fmt/format.h>
#include <catch2/catch.hpp>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "process.hpp"
#include "skip.hpp"

namespace fs = std::filesystem;
using namespace siloflux;

namespace {

const char* runuser = "/usr/sbin/runuser";

// The command as USER (primary group GROUP, supplementary EXTRA if given) under UMASK.
test::Result as(const std::string& user, const std::string& group, const std::string& extra,
                const std::string& umask, const std::string& cmd) {
    std::vector<std::string> argv{runuser, "-u", user, "-g", group};
    if (!extra.empty()) argv.insert(argv.end(), {"-G", extra});
    argv.insert(argv.end(), {"--", "/bin/sh", "-c", "umask " + umask + "; exec " + cmd});
    return test::run(argv);
}

struct stat file_stat(const std::string& path) {
    struct stat st {};
    REQUIRE(::stat(path.c_str(), &st) == 0);
    return st;
}

}  // namespace

TEST_CASE("a colleague reading a shared database never locks its owner out") {
    if (::geteuid() != 0) SILOFLUX_SKIP("needs root, to run as two users (runuser)");
    if (!fs::exists(runuser)) SILOFLUX_SKIP("no runuser (util-linux)");
    const passwd* owner = ::getpwnam("daemon");
    const passwd* colleague = ::getpwnam("nobody");
    const group* lab = ::getgrnam("users");
    if (!owner || !colleague || !lab)
        SILOFLUX_SKIP("needs the users daemon, nobody and group users");
    test::TempDir dir;
    // A shared folder without the setgid bit: new files take their maker's primary group, so
    // the side files' group is siloflux's to set.
    fs::permissions(dir.path(), fs::perms::all);
    const auto bin = dir.file("siloflux");  // a copy every user may run, wherever the build is
    fs::copy_file(test::bin(), bin);
    fs::permissions(bin, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec |
                             fs::perms::others_read | fs::perms::others_exec);
    for (int k = 0; k < 4; ++k) {  // four logger files, different bytes
        std::ofstream f(dir.file(fmt::format("r{}.csv", k)));
        f << "time_s,mass_g\n";
        for (int i = 0; i <= 100; ++i) f << fmt::format("{:.1f},{:.2f}\n", 0.1 * i, 3.0 * i + k);
    }
    auto import = [&](const std::string& db, int k, const std::string& umask) {
        return as(
            "daemon", "users", "", umask,
            fmt::format("{} import {} --db {}", bin, dir.file(fmt::format("r{}.csv", k)), db));
    };
    auto list = [&](const std::string& db, const std::string& extra) {
        return as("nobody", "nogroup", extra, "022",
                  fmt::format("{} trials list --db {}", bin, db));
    };

    SECTION("the group may write: the side files a colleague makes are the group's, g+w") {
        const auto db = dir.file("lab.db");
        auto made = import(db, 0, "002");
        INFO(made.err);
        REQUIRE(made.exit_code == 0);
        CHECK(file_stat(db).st_gid == lab->gr_gid);
        CHECK((file_stat(db).st_mode & 0777) == 0664);
        // A colleague in the group (primary group nogroup) reads it.
        auto seen = list(db, "users");
        INFO(seen.err);
        REQUIRE(seen.exit_code == 0);
        CHECK(seen.out.find("1 trial") != std::string::npos);
        for (const char* suffix : {"-wal", "-shm"}) {
            const auto side = db + suffix;
            if (!fs::exists(side)) continue;  // SQLite removed it at the last close
            INFO(side);
            CHECK(file_stat(side).st_gid == lab->gr_gid);
            CHECK((file_stat(side).st_mode & 0777) == 0664);
        }
        auto again = import(db, 1, "002");
        INFO(again.err);
        CHECK(again.exit_code == 0);
    }
    SECTION("the colleague may not write: the read leaves nothing behind") {
        const auto db = dir.file("own.db");
        auto made = import(db, 2, "022");  // rw-r--r--, the owner's alone
        INFO(made.err);
        REQUIRE(made.exit_code == 0);
        REQUIRE((file_stat(db).st_mode & 0777) == 0644);
        REQUIRE_FALSE(fs::exists(db + "-shm"));
        auto seen = list(db, "");
        INFO(seen.err);
        REQUIRE(seen.exit_code == 0);
        CHECK(seen.out.find("1 trial") != std::string::npos);
        // It used to leave -wal and -shm owned by nobody, mode 644: the owner's next write
        // failed with "attempt to write a readonly database".
        CHECK_FALSE(fs::exists(db + "-shm"));
        CHECK_FALSE(fs::exists(db + "-wal"));
        auto again = import(db, 3, "022");
        INFO(again.err);
        CHECK(again.exit_code == 0);
    }
}
