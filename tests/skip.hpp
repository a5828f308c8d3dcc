// A test that cannot run here (it needs root, a device, a program) must show as skipped, never
// as passed. Catch2 2.13 has no SKIP: the test prints this marker and returns, and CTest's
// SKIP_REGULAR_EXPRESSION (set for every test in tests/CMakeLists.txt) reports it skipped.
#pragma once

#include <catch2/catch.hpp>

#include <string>

// Ends the current test case as skipped, saying why.
#define SILOFLUX_SKIP(reason)                               \
    do {                                                    \
        WARN(std::string("SILOFLUX-SKIPPED: ") + (reason)); \
        return;                                             \
    } while (false)
