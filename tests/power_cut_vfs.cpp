#include "power_cut_vfs.hpp"

#include <fcntl.h>
#include <sqlite3.h>
#include <unistd.h>

#include <cstring>
#include <map>
#include <mutex>
#include <random>
#include <stdexcept>
#include <vector>

namespace siloflux::test::power_cut {

const char* to_string(Mode m) {
    switch (m) {
        case Mode::drop:
            return "drop";
        case Mode::subset:
            return "subset";
        case Mode::torn:
            return "torn";
    }
    return "?";
}

namespace {

// One change the OS holds in its cache: a write, or a truncation (new_bytes empty, `truncate`).
struct Pending {
    sqlite3_int64 offset = 0;
    std::string old_bytes;  // what the file held there before (up to its old size)
    sqlite3_int64 old_size = 0;
    std::string new_bytes;
    bool truncate = false;
    std::uint64_t order = 0;  // the write's number, over every file
};

struct State {
    std::mutex mutex;
    Plan plan;
    std::uint64_t writes = 0;
    std::map<std::string, std::vector<Pending>> pending;  // by path
    bool cut = false;
};

State& state() {
    static State s;
    return s;
}

sqlite3_vfs* real_vfs = nullptr;
sqlite3_vfs shim{};

struct File {
    sqlite3_file base;
    sqlite3_file* real;
    std::string* path;  // null for files without a name (temporary files)
};

sqlite3_io_methods methods{};

void pwrite_all(int fd, const std::string& bytes, sqlite3_int64 offset) {
    std::size_t done = 0;
    while (done < bytes.size()) {
        const ssize_t n = ::pwrite(fd, bytes.data() + done, bytes.size() - done,
                                   static_cast<off_t>(offset) + static_cast<off_t>(done));
        if (n <= 0) throw std::runtime_error("power_cut: pwrite failed");
        done += static_cast<std::size_t>(n);
    }
}

// Puts every file back as the disk holds it after the cut. Under the state's mutex.
void cut_power(State& s) {
    std::mt19937_64 rng(s.plan.seed);
    std::uint64_t last_order = 0;
    for (const auto& [path, list] : s.pending)
        for (const auto& p : list) last_order = std::max(last_order, p.order);
    for (auto& [path, list] : s.pending) {
        if (list.empty()) continue;
        const int fd = ::open(path.c_str(), O_RDWR | O_CLOEXEC);
        if (fd < 0) continue;  // deleted since: it stays deleted
        // Back to what was synced: undo in reverse order.
        for (auto it = list.rbegin(); it != list.rend(); ++it) {
            if (!it->old_bytes.empty()) pwrite_all(fd, it->old_bytes, it->offset);
            if (::ftruncate(fd, static_cast<off_t>(it->old_size)) != 0)
                throw std::runtime_error("power_cut: ftruncate failed");
        }
        // Then what reached the disk of the rest.
        for (const auto& p : list) {
            bool keep = false;
            std::string bytes = p.new_bytes;
            if (s.plan.mode == Mode::subset) keep = (rng() & 1U) != 0;
            if (s.plan.mode == Mode::torn) {
                keep = true;
                if (p.order == last_order) bytes.resize(bytes.size() / 2);  // half the page
            }
            if (!keep) continue;
            if (p.truncate) {
                if (::ftruncate(fd, static_cast<off_t>(p.offset)) != 0)
                    throw std::runtime_error("power_cut: ftruncate failed");
            } else {
                pwrite_all(fd, bytes, p.offset);
            }
        }
        ::fsync(fd);
        ::close(fd);
    }
    s.pending.clear();
    s.cut = true;
}

File* as_file(sqlite3_file* f) { return reinterpret_cast<File*>(f); }

int x_close(sqlite3_file* f) {
    auto* file = as_file(f);
    const int rc = file->real->pMethods ? file->real->pMethods->xClose(file->real) : SQLITE_OK;
    delete file->path;  // its unsynced writes stay pending, by path
    file->path = nullptr;
    return rc;
}

int x_read(sqlite3_file* f, void* buf, int amt, sqlite3_int64 off) {
    auto* r = as_file(f)->real;
    return r->pMethods->xRead(r, buf, amt, off);
}

int x_write(sqlite3_file* f, const void* buf, int amt, sqlite3_int64 off) {
    auto* file = as_file(f);
    auto* r = file->real;
    auto& s = state();
    std::unique_lock lock(s.mutex);
    if (s.cut) return SQLITE_IOERR_WRITE;
    if (file->path) {
        Pending p;
        p.offset = off;
        r->pMethods->xFileSize(r, &p.old_size);
        if (off < p.old_size) {
            const auto n = static_cast<int>(std::min<sqlite3_int64>(amt, p.old_size - off));
            p.old_bytes.resize(static_cast<std::size_t>(n));
            r->pMethods->xRead(r, p.old_bytes.data(), n, off);
        }
        p.new_bytes.assign(static_cast<const char*>(buf), static_cast<std::size_t>(amt));
        p.order = s.writes + 1;
        s.pending[*file->path].push_back(std::move(p));
    }
    const int rc = r->pMethods->xWrite(r, buf, amt, off);
    ++s.writes;
    if (s.plan.cut_at_write != 0 && s.writes == s.plan.cut_at_write) {
        cut_power(s);
        if (s.plan.on_cut) s.plan.on_cut();  // does not return
    }
    return rc;
}

int x_truncate(sqlite3_file* f, sqlite3_int64 size) {
    auto* file = as_file(f);
    auto* r = file->real;
    auto& s = state();
    std::unique_lock lock(s.mutex);
    if (s.cut) return SQLITE_IOERR_TRUNCATE;
    if (file->path) {
        Pending p;
        p.offset = size;
        p.truncate = true;
        r->pMethods->xFileSize(r, &p.old_size);
        if (size < p.old_size) {
            p.old_bytes.resize(static_cast<std::size_t>(p.old_size - size));
            r->pMethods->xRead(r, p.old_bytes.data(), static_cast<int>(p.old_bytes.size()), size);
        }
        p.order = s.writes;
        s.pending[*file->path].push_back(std::move(p));
    }
    return r->pMethods->xTruncate(r, size);
}

int x_sync(sqlite3_file* f, int flags) {
    auto* file = as_file(f);
    auto* r = file->real;
    auto& s = state();
    std::unique_lock lock(s.mutex);
    if (s.cut) return SQLITE_IOERR_FSYNC;
    const int rc = r->pMethods->xSync(r, flags);
    if (rc == SQLITE_OK && file->path) s.pending.erase(*file->path);  // on the disk now
    return rc;
}

int x_file_size(sqlite3_file* f, sqlite3_int64* size) {
    auto* r = as_file(f)->real;
    return r->pMethods->xFileSize(r, size);
}
int x_lock(sqlite3_file* f, int l) {
    auto* r = as_file(f)->real;
    return r->pMethods->xLock(r, l);
}
int x_unlock(sqlite3_file* f, int l) {
    auto* r = as_file(f)->real;
    return r->pMethods->xUnlock(r, l);
}
int x_check_reserved(sqlite3_file* f, int* out) {
    auto* r = as_file(f)->real;
    return r->pMethods->xCheckReservedLock(r, out);
}
int x_file_control(sqlite3_file* f, int op, void* arg) {
    auto* r = as_file(f)->real;
    return r->pMethods->xFileControl(r, op, arg);
}
int x_sector_size(sqlite3_file* f) {
    auto* r = as_file(f)->real;
    return r->pMethods->xSectorSize(r);
}
int x_device_characteristics(sqlite3_file* f) {
    // Without the claims of atomic or safe-append writes: the cut may tear a page.
    auto* r = as_file(f)->real;
    return r->pMethods->xDeviceCharacteristics(r) &
           ~(SQLITE_IOCAP_ATOMIC | SQLITE_IOCAP_ATOMIC512 | SQLITE_IOCAP_ATOMIC4K |
             SQLITE_IOCAP_SAFE_APPEND | SQLITE_IOCAP_POWERSAFE_OVERWRITE | SQLITE_IOCAP_SEQUENTIAL);
}
// The wal-index in shared memory: memory, not the disk; it is rebuilt after a crash.
int x_shm_map(sqlite3_file* f, int pg, int pgsz, int extend, void volatile** pp) {
    auto* r = as_file(f)->real;
    return r->pMethods->xShmMap(r, pg, pgsz, extend, pp);
}
int x_shm_lock(sqlite3_file* f, int offset, int n, int flags) {
    auto* r = as_file(f)->real;
    return r->pMethods->xShmLock(r, offset, n, flags);
}
void x_shm_barrier(sqlite3_file* f) {
    auto* r = as_file(f)->real;
    r->pMethods->xShmBarrier(r);
}
int x_shm_unmap(sqlite3_file* f, int del) {
    auto* r = as_file(f)->real;
    return r->pMethods->xShmUnmap(r, del);
}

int x_open(sqlite3_vfs*, sqlite3_filename name, sqlite3_file* f, int flags, int* out_flags) {
    auto* file = as_file(f);
    file->real = reinterpret_cast<sqlite3_file*>(reinterpret_cast<char*>(f) + sizeof(File));
    file->path = nullptr;
    file->base.pMethods = nullptr;
    const int rc = real_vfs->xOpen(real_vfs, name, file->real, flags, out_flags);
    if (rc != SQLITE_OK) return rc;
    if (name) file->path = new std::string(name);
    file->base.pMethods = &methods;
    return rc;
}

int x_delete(sqlite3_vfs*, const char* name, int sync_dir) {
    auto& s = state();
    std::unique_lock lock(s.mutex);
    if (s.cut) return SQLITE_IOERR_DELETE;
    s.pending.erase(name);
    return real_vfs->xDelete(real_vfs, name, sync_dir);
}

int x_access(sqlite3_vfs*, const char* name, int flags, int* out) {
    return real_vfs->xAccess(real_vfs, name, flags, out);
}
int x_full_pathname(sqlite3_vfs*, const char* name, int n, char* out) {
    return real_vfs->xFullPathname(real_vfs, name, n, out);
}
int x_randomness(sqlite3_vfs*, int n, char* out) { return real_vfs->xRandomness(real_vfs, n, out); }
int x_sleep(sqlite3_vfs*, int us) { return real_vfs->xSleep(real_vfs, us); }
int x_current_time(sqlite3_vfs*, double* t) { return real_vfs->xCurrentTime(real_vfs, t); }
int x_last_error(sqlite3_vfs*, int n, char* out) {
    return real_vfs->xGetLastError ? real_vfs->xGetLastError(real_vfs, n, out) : 0;
}
int x_current_time_int64(sqlite3_vfs*, sqlite3_int64* t) {
    return real_vfs->xCurrentTimeInt64(real_vfs, t);
}

}  // namespace

void install(const Plan& plan) {
    auto& s = state();
    {
        std::unique_lock lock(s.mutex);
        s.plan = plan;
        s.writes = 0;
        s.pending.clear();
        s.cut = false;
    }
    if (real_vfs) return;
    real_vfs = sqlite3_vfs_find(nullptr);
    if (!real_vfs) throw std::runtime_error("power_cut: no default VFS");
    methods.iVersion = 2;  // with the shared-memory methods WAL needs; no memory mapping
    methods.xClose = x_close;
    methods.xRead = x_read;
    methods.xWrite = x_write;
    methods.xTruncate = x_truncate;
    methods.xSync = x_sync;
    methods.xFileSize = x_file_size;
    methods.xLock = x_lock;
    methods.xUnlock = x_unlock;
    methods.xCheckReservedLock = x_check_reserved;
    methods.xFileControl = x_file_control;
    methods.xSectorSize = x_sector_size;
    methods.xDeviceCharacteristics = x_device_characteristics;
    methods.xShmMap = x_shm_map;
    methods.xShmLock = x_shm_lock;
    methods.xShmBarrier = x_shm_barrier;
    methods.xShmUnmap = x_shm_unmap;

    shim.iVersion = 2;
    shim.szOsFile = static_cast<int>(sizeof(File)) + real_vfs->szOsFile;
    shim.mxPathname = real_vfs->mxPathname;
    shim.zName = "siloflux-power-cut";
    shim.xOpen = x_open;
    shim.xDelete = x_delete;
    shim.xAccess = x_access;
    shim.xFullPathname = x_full_pathname;
    shim.xRandomness = x_randomness;
    shim.xSleep = x_sleep;
    shim.xCurrentTime = x_current_time;
    shim.xGetLastError = x_last_error;
    shim.xCurrentTimeInt64 = x_current_time_int64;
    if (sqlite3_vfs_register(&shim, 1) != SQLITE_OK)
        throw std::runtime_error("power_cut: cannot register the VFS");
}

std::uint64_t writes() {
    auto& s = state();
    std::unique_lock lock(s.mutex);
    return s.writes;
}

}  // namespace siloflux::test::power_cut
