// libFuzzer target: `import --format capture` on arbitrary files. A bad file is a daq::BadFile
// (exit code 2 at the CLI), never a crash.
#include <cstddef>
#include <cstdint>
#include <fstream>
#include <string>

#include <unistd.h>

#include "daq/importers.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    static const std::string path = "/tmp/siloflux-fuzz-capture-" + std::to_string(::getpid());
    {
        std::ofstream f(path, std::ios::binary | std::ios::trunc);
        f.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
    }
    try {
        (void)siloflux::daq::read_capture(path);
    } catch (const siloflux::daq::BadFile&) {
    }
    return 0;
}
