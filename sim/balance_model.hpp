// What the balance shows while a simulated discharge lands on it: the collected mass (grains
// land after falling from the aperture to the container), the impact force of the falling
// stream (about Q v_impact / g on the reading, gone while the flow stops), and the balance's own
// response (a first-order filter). Noise, 0.01 g steps and the stability flag are the simulated
// balance's (daq/simulated_balance). SI units inside; the signal is in grams for the balance.
#pragma once

#include <vector>

namespace siloflux::sim {

struct BalanceModelConfig {
    double drop_height_m = 0.3;      // from the aperture to the container's floor
    double exit_velocity_m_s = 0.3;  // grains' mean speed through the aperture (~ sqrt(g D))
    double filter_tau_s = 0.15;      // the balance's filter (its menu's filter level)
    double impact_window_s = 0.05;   // the flux Q in Q v / g is averaged over this long
    double open_at_s = 2.0;          // the balance's clock runs this long before the opening
    double g = 9.81;
    void validate() const;  // throws std::invalid_argument naming the field
    // Fall time from the aperture with the exit velocity: h = u t + g t^2 / 2.
    double fall_time_s() const;
    // Impact speed on the container: sqrt(u^2 + 2 g h).
    double impact_velocity_m_s() const;
};

// A signal on a uniform time grid, linearly interpolated, held constant outside it.
struct SampledSignal {
    double t0 = 0, dt = 1e-3;
    std::vector<double> v;
    double at(double t) const;
};

// From the mass that left the silo, M_out(t) (t = 0 at the opening, kg, increasing), to the
// balance reading in grams on the balance's clock (t = 0 at its first print command).
SampledSignal balance_signal(const std::vector<double>& t_s, const std::vector<double>& mass_out_kg,
                             const BalanceModelConfig& config, double grid_dt_s = 1e-3);

}  // namespace siloflux::sim
