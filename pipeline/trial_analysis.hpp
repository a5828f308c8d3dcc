// One trial's flux analysis: read the samples from the database, convert them to kg, run the
// analysis and (optionally) store the result as an analysis record.
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>

#include "analysis/flux_fit.hpp"
#include "analysis/sample_clock.hpp"
#include "analysis/tare.hpp"
#include "db/trials.hpp"

namespace siloflux::pipeline {

inline constexpr const char* flux_method = "flux-window";
// 2: a continuous stream is analysed on the balance's clock (analysis/sample_clock.hpp).
inline constexpr const char* flux_method_version = "2";

struct TrialAnalysis {
    db::TrialSummary trial;
    analysis::FluxResult flux;
    analysis::WindowConfig config;
    // The times the flux was fitted against: a continuous stream's on the balance's clock, else
    // (poll mode, imports, simulations without a balance, --host-times) the recorded ones.
    analysis::SampleClock clock;
    // Tares or zeros pressed during the trial (falls no flow makes): M(t) was stitched across
    // them before the window and the fit (analysis/tare.hpp), in kg.
    std::vector<analysis::TareStep> tares;
    nlohmann::json json() const;  // the result as `analyze --json` prints it
};

// A stored sample's value in grams (the balance may have sent kg, mg, oz, ...). Throws BadInput
// for a unit that is not a mass (a counting or percent mode), naming the trial, the sample and the
// unit.
double sample_grams(double value, const std::string& unit, std::int64_t trial_id,
                    std::int64_t sample);
// Every sample of a trial's series in grams, or in kg (grams / 1000), by sample_grams.
std::vector<double> masses_g(const db::SampleSeries& s, std::int64_t trial_id);
std::vector<double> masses_kg(const db::SampleSeries& s, std::int64_t trial_id);

// The window rule a trial was recorded for: a simulated or LIGGGHTS trial stores the DEM's
// (0.5-2.5 kg, S.III) in its scenario as "analysis_window"; a bench trial has the bench's
// (0.5-2 kg, 30 s from 1 s after the opening, S.I).
analysis::WindowConfig trial_window(db::Database& db, const db::TrialSummary& trial);
nlohmann::json window_json(const analysis::WindowConfig& w);
// Throws db::BadInput for a malformed one.
analysis::WindowConfig window_from_json(const nlohmann::json& j);

// Which times a trial's flux is fitted against.
enum class TimeBasis {
    balance_clock,  // a continuous (CP) stream's on the balance's own cadence; others as stored
    host,           // as stored: the host's stamps of each line
};

// Throws db::BadInput for an unknown trial or a sample whose unit is not a mass. Without a
// window, the trial's own (trial_window).
TrialAnalysis analyse_trial(db::Database& db, const std::string& id_or_uid,
                            const std::optional<analysis::WindowConfig>& config = std::nullopt,
                            TimeBasis times = TimeBasis::balance_clock);
TrialAnalysis analyse_trial(db::Database& db, const db::TrialSummary& trial,
                            const std::optional<analysis::WindowConfig>& config = std::nullopt,
                            TimeBasis times = TimeBasis::balance_clock);

// Appends an analysis record (never overwrites). Returns its id.
std::int64_t store_analysis(db::Database& db, const TrialAnalysis& a);

// The DEM's own results for a simulated trial (its Q, the aperture fields; mini-DEM or
// LIGGGHTS), stored beside the trial as an analysis record of method 'dem'.
std::int64_t store_dem_record(db::Database& db, std::int64_t trial_id, const nlohmann::json& params,
                              const nlohmann::json& results);

// A trial written in one go (an import) that failed half-way is removed again; never throws.
void discard_trial(db::Database& db, std::int64_t trial_id) noexcept;

}  // namespace siloflux::pipeline
