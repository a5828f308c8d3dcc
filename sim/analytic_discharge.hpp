// The analytic mass model of a discharge, for the simulated balance: a tared container, an
// opening time, a flux that ramps up over a short onset and then stays constant, and an end when
// the fill has drained. `simulate` gives the simulated balance the DEM's M(t) in its place.
#pragma once

namespace siloflux::sim {

struct AnalyticDischarge {
    double flux_g_s = 200.0;   // steady mass flux Q
    double open_at_s = 2.0;    // aperture opens this long after the clock starts
    double onset_s = 0.3;      // the flux ramps linearly from 0 to Q over this time
    double fill_g = 3000.0;    // everything in the silo; the flow ends when it has drained
    double container_g = 0.0;  // gross mass on the pan before the opening (0: tared container)

    // Throws std::invalid_argument naming the bad field.
    void validate() const;
    // Mass on the pan at time t (s since the clock started), in grams, without noise.
    double mass_g(double t_s) const;
    // Time at which the last grain has landed.
    double end_s() const;
};

}  // namespace siloflux::sim
