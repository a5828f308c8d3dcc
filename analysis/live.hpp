// The live view's numerics, for the recording in progress: the running flux of the live line
// and the detection of a flow that has ended (or stopped: a clog). Fed one reading at a time.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace siloflux::analysis {

// The flux over the last `window_s` of readings: the slope of the one line fit (fit_line) of
// M(t) over that window, in kg/s; none with fewer than 5 readings or no spread in time.
class RunningFlux {
  public:
    explicit RunningFlux(double window_s = 5.0) : window_s_(window_s) {}
    void add(double t_s, double m_g);
    std::optional<double> kg_s() const;

  private:
    double window_s_;
    std::vector<double> t_, m_;
    std::size_t first_ = 0;  // the oldest reading in the window
};

// The flow has ended: the mass rose by 20 g or more, then stayed within 0.5 g for 3 s.
// With a fill known and less than 90 % of it out, a flow that stopped is a clog, not the end:
// the trial waits up to clog_wait_s for it to resume (an arch that breaks, a tap on the silo),
// and ends only if it does not.
class DrainDetector {
  public:
    DrainDetector(std::optional<double> fill_kg, double clog_wait_s)
        : fill_g_(fill_kg ? std::optional<double>(*fill_kg * 1000.0) : std::nullopt),
          wait_s_(clog_wait_s) {}
    struct Verdict {
        bool end = false;
        std::string reason;                                        // why it ends
        std::optional<std::pair<std::string, std::string>> event;  // (kind, note) to record
    };
    Verdict add(double t_s, double m_g);

  private:
    std::optional<double> fill_g_;
    double wait_s_;
    std::optional<double> first_;
    bool rose_ = false, waiting_ = false;
    double level_ = -1e300, since_ = 0;
};

}  // namespace siloflux::analysis
