// A tare or a zero pressed on the balance during a trial: the reading falls at once by most of
// the load (a tare sets the display to zero with the load on the pan), which no flow does (the
// mass on the pan only grows while grains fall into it). Found in M(t) by the size of the fall
// against the reading's own noise, and stitched: the samples after it are raised by the load
// the tare took off, so that the steady window and the fit see one discharge.
#pragma once

#include <cstddef>
#include <vector>

namespace siloflux::analysis {

struct TareStep {
    std::size_t index = 0;  // the first sample after the fall
    double t_s = 0;
    double before = 0, after = 0;  // the readings on either side (the series' unit)
    // What stitch() adds to the samples from `index` on: the level the local slope carries the
    // reading before to at t_s, less the reading after.
    double offset = 0;
};

// The reading's noise, one standard deviation: the median absolute second difference (which a
// steady flow's slope does not enter) scaled for normal noise (1.4826 / √6), and never below
// `floor` (the balance's readability).
double reading_noise(const std::vector<double>& m, double floor);

// Whether a fall from `before` to `after` between two readings is a tare or a zero: larger than
// 10 σ, from a load of more than 10 σ, to less than a fifth of it.
bool is_tare_step(double before, double after, double sigma);

// Every such fall in M(t) (t strictly increasing, m in any unit), with its offset. `floor`: the
// readability in m's unit (0.01 g is 1e-5 kg).
std::vector<TareStep> find_tare_steps(const std::vector<double>& t, const std::vector<double>& m,
                                      double floor);

// M(t) with each step's later samples raised by its offset (steps as find_tare_steps gives them).
std::vector<double> stitch_tares(std::vector<double> m, const std::vector<TareStep>& steps);

}  // namespace siloflux::analysis
