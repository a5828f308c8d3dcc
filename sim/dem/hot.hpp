// The DEM's compile-time switches for its hot loops, and the cache-line prefetching they use.
// Included only by sim/dem/*.cpp.
#pragma once

#include <array>
#include <cstddef>

#if defined(__x86_64__) || defined(__i386__)
#include <cpuid.h>
#endif

// The hot loops (forces, neighbour build, step) are compiled twice, for x86-64-v3 (AVX2, FMA) and
// for the x86-64 baseline; the one to run is chosen when the program loads, by what the CPU has.
// The gain is the fused multiply-adds (measured in docs/dem.md, "Speed").
// So M(t) for a seed is identical between runs on one CPU kind (and any thread count), not between
// a CPU with FMA and one without. Left out under clang (the fuzzers and clang-tidy).
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define SILOFLUX_HOT __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define SILOFLUX_HOT
#endif
// The loops of the kernel, the scan and the step have no dependence between iterations (their
// writes go to distinct slots): tell GCC, which otherwise cannot prove it through the index arrays.
#if defined(__GNUC__) && !defined(__clang__)
#define SILOFLUX_IVDEP _Pragma("GCC ivdep")
#else
#define SILOFLUX_IVDEP
#endif

namespace siloflux::sim::dem::detail {

// Whether the CPU has PREFETCHW (x86: CPUID 0x80000001, ECX bit 8), which asks for a line to be
// written: the line comes with the other cores' copies dropped. Without -mprfchw (the build does
// not assume the CPU) GCC turns a write prefetch into a read one, after which the first store
// still waits for the other core to drop its copy.
inline bool has_prefetchw() {
#if defined(__x86_64__) || defined(__i386__)
    unsigned a = 0, b = 0, c = 0, d = 0;
    return __get_cpuid(0x80000001u, &a, &b, &c, &d) && (c & bit_PRFCHW) != 0;
#else
    return false;
#endif
}
inline const bool prefetchw_ok = has_prefetchw();

inline void prefetch_write(const char* p) {
#if defined(__x86_64__) || defined(__i386__)
    if (prefetchw_ok) {
        asm volatile("prefetchw %0" : : "m"(*p));
        return;
    }
#endif
    __builtin_prefetch(p, 1, 3);
}

// Asks for the cache line holding p, to be read or to be written.
inline void prefetch_line(const char* p, bool write) {
    if (write)
        prefetch_write(p);
    else
        __builtin_prefetch(p, 0, 3);
}

// Asks for the cache lines of a few memory regions ahead of their use, a given number of lines
// at a time (so that the requests overlap the work between two calls, rather than filling the
// core's queue of misses at once). Only a hint: nothing depends on it but the time.
class LinePrefetcher {
  public:
    void add(const void* p, std::size_t bytes, bool write) {
        if (n_ < regions_.size() && bytes > 0)
            regions_[n_++] = {static_cast<const char*>(p), bytes, write};
    }
    void issue(int lines) {
        for (; lines > 0 && at_ < n_; --lines) {
            const Region& r = regions_[at_];
            prefetch_line(r.p + off_, r.write);
            off_ += 64;
            if (off_ >= r.bytes) ++at_, off_ = 0;
        }
    }

  private:
    struct Region {
        const char* p;
        std::size_t bytes;
        bool write;
    };
    std::array<Region, 16> regions_{};
    std::size_t n_ = 0, at_ = 0, off_ = 0;
};

}  // namespace siloflux::sim::dem::detail
