// Reads "value se" lines from stdin and prints, for each, report::value_with_error(value, se) and
// report::two_digits(se), tab-separated. For tests/web/numbers.test.mjs, which checks the
// dashboard's numbers (web/src/numbers.js) against them.
#include <fmt/format.h>

#include <iostream>
#include <string>

#include "report/numbers.hpp"

int main() {
    std::string v, se;
    while (std::cin >> v >> se) {
        const double a = std::stod(v), b = std::stod(se);
        fmt::print("{}\t{}\n", siloflux::report::value_with_error(a, b),
                   siloflux::report::two_digits(b));
    }
    return 0;
}
