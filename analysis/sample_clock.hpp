// The balance's own sample times, from the host's time stamps of a continuous stream.
// Pure numerics: no I/O. Times in s.
//
// In continuous print (CP) the balance sends a line every display update, on its own clock. The
// host stamps each line when a read returns it: late by the scheduler, the pty or USB latency,
// in bursts when the machine is loaded (a line 200 ms late and the next two with it). Those
// stamps put errors on the time axis that the slope's error model (white or AR(1) noise in the
// mass) does not describe. The balance's cadence does not jitter: each line's slot is its
// sequence number, with a slot added for a line that never came, and the times are the line
// through (slot, stamp). A restart of the stream (a stall, a reconnect) starts a new segment
// with its own phase; all segments share the one period.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "analysis/flux_fit.hpp"

namespace siloflux::analysis {

struct SampleClock {
    bool used = false;        // false: `t_s` are the host's stamps, `note` says why
    std::string note;         // what was done, or why not
    std::vector<double> t_s;  // the times to analyse with (the balance's, or the host's)
    double period_s = 0;      // the balance's interval, fitted ...
    double period_se_s = 0;   // ... its standard error (AR(1) residuals, as the slope's)
    double period_dof = 0;    // ... and that error's degrees of freedom
    double jitter_rms_s = 0;  // host stamp minus the balance's time: rms ...
    double jitter_max_s = 0;  // ... and the largest (a stamp is late, never early)
    int segments = 0;         // stretches of one phase (a restart starts a new one)
    std::size_t missed = 0;   // slots without a line (a bad line, a line lost)
};

// The host's stamps of a continuous stream, in order. Fewer than 20 samples, or a stream whose
// stamps do not follow one cadence (poll answers, a logger's irregular rows: the fitted period
// more than 5 % off the median interval, or an rms jitter above 30 % of it), keep the host's.
SampleClock balance_clock(const std::vector<double>& host_t_s);

// A flux fitted on the balance's clock is in the host's seconds only as far as the period is
// known: its relative error joins Q's standard error (in quadrature, Satterthwaite degrees of
// freedom, the 95 % interval again from Student's t). Nothing for a clock not used.
void carry_clock_error(FluxResult& flux, const SampleClock& clock);

}  // namespace siloflux::analysis
