// A SQLite VFS for tests that cuts the power: registered over the default VFS ("unix"), it
// passes every call through but remembers each write the OS has not been told to put on disk
// (no xSync since), as SQLite's own crash tests do ("How SQLite Is Tested", crash testing).
// At a chosen write it "cuts the power": the file of every unsynced write is put back as the
// disk would hold it, and the process must then end at once (`on_cut` does, with _exit): what a
// machine that loses power leaves behind.
//
// What the disk holds after the cut, by mode:
//   drop:    every unsynced write lost;
//   subset:  a random subset of them kept (pages reach the disk in any order);
//   torn:    every unsynced write kept but the last, of which only the first half reached it.
// Writes are remembered by path, so a file closed before the cut loses its unsynced writes too.
// A deleted file stays deleted (the directory is taken as durable).
#pragma once

#include <cstdint>
#include <functional>
#include <string>

namespace siloflux::test::power_cut {

enum class Mode { drop, subset, torn };
const char* to_string(Mode m);

struct Plan {
    std::uint64_t cut_at_write =
        0;  // the write (counted from 1, every file) that is the last; 0: never
    Mode mode = Mode::drop;
    std::uint64_t seed = 1;  // for Mode::subset
    // Called once the disk is as the cut leaves it, from the thread that wrote; must not
    // return (it should _exit): nothing after the cut may reach the files.
    std::function<void()> on_cut;
};

// Registers the shim as the default VFS (once; later calls change the plan). Every database
// opened afterwards in this process goes through it.
void install(const Plan& plan);
// xWrite calls so far (with the plan's counting).
std::uint64_t writes();

}  // namespace siloflux::test::power_cut
