// The mass flux Q of one trial from its M(t): the opening, the steady window, the least-squares
// slope with an honest standard error, and a classification of the flow.
// Pure numerics: no I/O. Times in s, masses in kg, Q in kg/s.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace siloflux::analysis {

struct LinearFit {
    double slope = 0, intercept = 0;
    double slope_se = 0;  // ordinary least squares standard error (white residuals assumed)
    double r2 = 0;
    double residual_sd = 0;
    std::size_t n = 0;
};

// The median (0 for none; the mean of the middle two for an even count).
double median(std::vector<double> v);

// Least squares of y on x over [i0, i1). Needs at least 3 points with distinct x.
LinearFit fit_line(const std::vector<double>& x, const std::vector<double>& y, std::size_t i0,
                   std::size_t i1);

// The slope of M(t) with an uncertainty that holds for serially correlated residuals (the
// balance's filter correlates them): OLS, an AR(1) model of the residuals with a
// bias-corrected coefficient, and Satterthwaite degrees of freedom (flux_fit.cpp says how).
inline constexpr double ar1_rho_max = 0.995;  // the AR(1) coefficient is not taken above this
inline constexpr double ar1_rho_min = -0.9;   // nor below this
inline constexpr double dof_min = 1.0;        // nor the degrees of freedom below this
struct SlopeInterval {
    LinearFit fit;
    double se = 0;    // standard error of the slope
    double rho = 0;   // the AR(1) coefficient of the residuals
    double dof = 0;   // effective degrees of freedom of `se`
    double ci95 = 0;  // half-width of the 95 % interval: Student's t at `dof` times `se`
    bool rho_at_limit = false, dof_at_floor = false;
    std::string method;
};
// Needs at least 3 points with distinct t (else se, dof and ci95 stay 0).
SlopeInterval slope_interval(const std::vector<double>& t, const std::vector<double>& m);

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
std::optional<WindowRule> parse_window_rule(std::string_view s);  // to_string's names

// The flow's class (see analyse_flux): an enum here, its name where JSON or a line is written.
// `unclassified` (named "") is a record refused before the flow could be told.
enum class FlowClass { unclassified, no_flow, clogged, intermittent, drained, ended, steady };
const char* to_string(FlowClass c);
std::optional<FlowClass> parse_flow_class(std::string_view s);  // to_string's names

// How the flow ended: `running` (named "": it ran to the end of the record, or of its simulated
// supply), drained, clogged, or ended (no fill known: the record cannot tell which).
enum class FlowEnd { running, drained, clogged, ended };
const char* to_string(FlowEnd e);

struct Clog {
    double t_s = 0;         // when the flow stopped
    double duration_s = 0;  // how long it stayed stopped
};

struct FluxResult {
    bool ok = false;
    std::string message;  // why not ok, or a remark on the window used
    FlowClass classification = FlowClass::unclassified;  // the flow: see analyse_flux
    FlowEnd flow_end = FlowEnd::running;
    // What Q was fitted over, apart from the flow's class: "whole window" (the mass or time
    // window, no stop inside it), "flowing parts" (a stop inside the window left out, one slope
    // with an intercept per part) or "steady stretch" (neither window fits: the longest stretch
    // between the transients and the stops).
    std::string window_basis;
    double Q_kg_s = 0, Q_se_kg_s = 0, r2 = 0;
    double Q_ci95_kg_s = 0;  // half-width of the 95 % interval (Student's t, `dof`)
    double dof = 0;          // effective degrees of freedom of the standard error
    double rho = 0;          // the residuals' AR(1) coefficient
    std::string se_method;
    // What makes the number less than it seems, each also said in `message`:
    //   few_dof       fewer than 3 degrees of freedom: the interval is wide and itself uncertain
    //   rho_at_limit  the residuals' correlation at ar1_rho_max: the error may be larger still
    //   dof_at_floor  the degrees of freedom at dof_min
    //   curved_window the slope changes by more than curvature_flag across the window
    //   short_flow    the flow was too short for the mass window to hold 10 samples (a fast
    //                 flow at 10 Hz): the steady stretch of the flow was fitted instead
    std::vector<std::string> flags;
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
    int stops_in_window = 0;  // clogs that overlap the window, left out of the fit
    // The stretches left out of the window (a stop, a little before it and onset_skip_s after
    // it): Q is the flux of the flowing parts, one slope with an intercept per segment.
    std::vector<std::pair<double, double>> window_gaps;
    double Q_with_stops_kg_s = 0;  // the mean flux over the window, the stops included
    // The fitted line of each flowing segment of the window (one without a stop: one segment):
    // the reading M = intercept_kg + Q_kg_s t over [t0_s, t1_s], in kg.
    struct Segment {
        double t0_s = 0, t1_s = 0, intercept_kg = 0;
    };
    std::vector<Segment> segments;
    // The flow ended before the record did (t_end_s), and not at a simulated supply's end.
    bool flow_ended = false;
    // The window's last sample is not after the end of flow (always, without an end).
    bool window_closed_before_end = true;
};

// Times that differ by less than this are the same time, at a window's bounds: on an exact
// clock (a simulated stream, the balance's reconstructed one) a sample falls on a bound, and
// rounding must not decide whether it is in.
inline constexpr double time_slack_s = 1e-6;
// How long before a stop the window's flowing part ends (the stream's impact force fades).
inline constexpr double stop_margin_s = 0.3;
// A short flow's steady stretch: its samples whose local slope (over their two neighbours) is
// within this share of the flow's median slope.
inline constexpr double short_flow_steady = 0.15;
// A relative change of the slope across the window above this says the window is not a line:
// the result is flagged curved_window.
inline constexpr double curvature_flag = 0.1;

// A simulated discharge's end (a DEM run stops after its discharge time): a flow that ends
// less than this before it ended with its supply, not by a clog.
inline constexpr double supply_end_margin_s = 1.0;

// `t_s`, `m_kg`: the samples in time order (the reading in kg). `marked_open_s`: the operator's
// mark of the opening, if any. `fill_kg`: what was in the silo, if known (tells a clog from a
// drained silo). `supply_end_s`: when a simulated supply ended (the DEM's discharge time on
// the record's clock), if the record is of one.
//
// classification, the flow (the first that applies):
//   no_flow       the reading never rose
//   clogged       the flow ended before the record, under 90 % of the known fill discharged
//   intermittent  the flow stopped (a clog of at least clog_min_s) and resumed, once or more,
//                 anywhere in the record (`clogs`; `stops_in_window` says whether the window
//                 holds one, and `window_basis` what Q was fitted over)
//   drained       the flow ended, at least 90 % of the known fill discharged
//   ended         the flow ended before the record and no fill is known (a clog or an empty
//                 silo: the record cannot tell which)
//   steady        the flow ran to the end of the record (or of its simulated supply)
FluxResult analyse_flux(const std::vector<double>& t_s, const std::vector<double>& m_kg,
                        std::optional<double> marked_open_s, const WindowConfig& config = {},
                        std::optional<double> fill_kg = std::nullopt,
                        std::optional<double> supply_end_s = std::nullopt);

}  // namespace siloflux::analysis
