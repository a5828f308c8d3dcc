// Figures (PLplot, PNG and SVG) and parameter tables for a campaign: the paper's Fig. 2 inset
// per trial, Fig. 2 (Q vs D), Fig. 3c (<phi>_A vs D/d), Figs. 4 and S7 (F vs D/d with the laws).
#pragma once

#include <string>
#include <vector>

#include "pipeline/campaign_analysis.hpp"

namespace siloflux::report {

struct PlotSeries {
    enum class Style { line, dashed, points };
    std::vector<double> x, y, y_lo, y_hi;  // y_lo/y_hi: optional error bars
    std::string label;
    int color = 1;  // index into the report's palette
    Style style = Style::line;
};

struct PlotSpec {
    std::string title, xlabel, ylabel;
    bool log_x = false, log_y = false;
    std::vector<PlotSeries> series;
};

// Writes PATH.png and PATH.svg. Throws std::runtime_error naming the file.
void write_plot(const PlotSpec& spec, const std::string& path_without_extension);

struct ReportFiles {
    std::vector<std::string> written;
};

// Writes the campaign's figures and tables into `dir` (created if needed); `per_trial` adds
// one M(t) figure per analysed trial.
ReportFiles write_report(db::Database& db, const pipeline::CampaignRun& run, const std::string& dir,
                         bool per_trial);

}  // namespace siloflux::report
