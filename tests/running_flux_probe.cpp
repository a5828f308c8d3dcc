// Reads "t_s m_g" lines from stdin and prints, after each, the live line's running flux
// (analysis::RunningFlux) in g/s with 17 significant digits, or "null". For
// tests/web/running.test.mjs, which checks the dashboard's runningSlope against it.
#include <fmt/format.h>

#include <iostream>

#include "analysis/live.hpp"

int main() {
    siloflux::analysis::RunningFlux q;
    double t = 0, m = 0;
    while (std::cin >> t >> m) {
        q.add(t, m);
        if (auto v = q.kg_s())
            fmt::print("{:.17g}\n", *v * 1000.0);
        else
            fmt::print("null\n");
    }
    return 0;
}
