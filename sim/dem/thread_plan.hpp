// The passes over the grains by thread: included by the DEM's sources that run one.
#pragma once

#ifdef _OPENMP
#include <omp.h>
#endif

#include "sim/dem/silo.hpp"

namespace siloflux::sim::dem {

// Runs f(t, b, e) on each thread t of the team, over its span [b, e): a pass over the grains
// in which each thread takes the grains whose lines it has in its cache from the force pass.
template <class F>
void Silo::on_spans(F&& f) {
    const int nt = team();
#pragma omp parallel num_threads(nt) if (nt > 1)
    {
        std::size_t t = 0;
#ifdef _OPENMP
        t = static_cast<std::size_t>(omp_get_thread_num());
#endif
        const auto [b, e] = span(t, static_cast<std::size_t>(nt));
        f(t, b, e);
    }
}

// The first of grain i's slots whose upper grain is at or beyond `e` (the row is sorted by j).
[[gnu::always_inline]] inline std::size_t Silo::split_at(std::size_t i, std::size_t e) const {
    std::size_t k = nb_start_[i + 1];
    while (k > nb_start_[i] && static_cast<std::size_t>(nb_j_[k - 1]) >= e) --k;
    return k;
}

}  // namespace siloflux::sim::dem
