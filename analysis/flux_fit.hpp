// The mass flux Q of one trial from its M(t): the opening, the steady window, the least-squares
// slope with an honest standard error, and a classification of the flow.
// Pure numerics: no I/O. Times in s, masses in kg, Q in kg/s.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

namespace siloflux::analysis {

struct LinearFit {
    double slope = 0, intercept = 0;
    double slope_se = 0;  // ordinary least squares standard error (white residuals assumed)
    double r2 = 0;
    double residual_sd = 0;
    std::size_t n = 0;
};

// Least squares of y on x over [i0, i1). Needs at least 3 points with distinct x.
LinearFit fit_line(const std::vector<double>& x, const std::vector<double>& y, std::size_t i0,
                   std::size_t i1);

struct WindowConfig {
    double m_lo_kg = 0.5;       // mass window: from this much discharged ...
    double m_hi_kg = 2.0;       // ... to this much (Supplement S.I: the first 0.5-2 kg)
    double t_delay_s = 1.0;     // time window, for small fluxes: from this long after the opening
    double t_len_s = 30.0;      // ... for this long (S.I: 30 s starting 1 s after opening)
    double onset_skip_s = 1.0;  // steady-stretch fallback: skip this much after the opening
    double clog_min_s = 1.0;    // a stop of at least this long is a clog
    void validate() const;      // throws std::invalid_argument naming the field
};

enum class WindowRule { mass, time, steady_stretch };
const char* to_string(WindowRule r);

struct Clog {
    double t_s = 0;         // when the flow stopped
    double duration_s = 0;  // how long it stayed stopped
};

struct FluxResult {
    bool ok = false;
    std::string message;         // why not ok, or a remark on the window used
    std::string classification;  // steady | intermittent | clogged | no_flow
    double Q_kg_s = 0, Q_se_kg_s = 0, r2 = 0;
    double Q_ci95_kg_s = 0;  // half-width of the 95 % interval (Student's t, `dof`)
    double dof = 0;          // effective degrees of freedom of the residuals
    std::string se_method;
    WindowRule rule = WindowRule::mass;
    double t0_s = 0, t1_s = 0, m0_kg = 0, m1_kg = 0;  // the window: times and M - M_open
    std::size_t n = 0;                                // samples in the window
    double t_open_s = 0;
    bool opening_marked = false;    // from the operator's mark, not detected
    double m_open_kg = 0;           // the reading at the opening
    std::optional<double> t_end_s;  // end of flow, when it was seen
    double discharged_kg = 0;       // total M - M_open at the end of the record
    double curvature = 0;  // relative change of the slope across the window (quadratic fit)
    std::size_t outliers_removed = 0;
    std::vector<Clog> clogs;
};

// `t_s`, `m_kg`: the samples in time order (the reading in kg). `marked_open_s`: the operator's
// mark of the opening, if any. `fill_kg`: what was in the silo, if known (tells a clog from a
// drained silo).
FluxResult analyse_flux(const std::vector<double>& t_s, const std::vector<double>& m_kg,
                        std::optional<double> marked_open_s, const WindowConfig& config = {},
                        std::optional<double> fill_kg = std::nullopt);

}  // namespace siloflux::analysis
