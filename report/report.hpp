// Figures (PLplot, PNG and SVG) and parameter tables for a campaign, each figure named after the
// paper's figure it reproduces: fig2 (Q vs D with Q_ff, an M(t) inset), fig3a (<u_z>_A/sqrt(gD)
// from the DEM), fig3c (<phi>_A by mass conservation), fig4 (F with the exponential and
// Beverloo), figS3 (u_c and <u_z>_A from the DEM), figS4 (<phi>_A, DEM and, where the campaign has
// them, experiments), figS7 (F of experiments and simulations with every law), and M(t) per trial
// (the Fig. 2 inset).
#pragma once

#include <string>
#include <vector>

#include "db/pictures.hpp"
#include "pipeline/campaign_analysis.hpp"
#include "pipeline/dem_runner.hpp"

namespace siloflux::report {

struct PlotSeries {
    enum class Style { line, dashed, points };
    // The points' marker: filled for measurements, open for the DEM's, a second shape for a
    // second quantity of the same grains (Fig. S3's u_c beside <u_z>_A).
    enum class Marker { disc, square, circle, triangle };
    std::vector<double> x, y, y_lo, y_hi;  // y_lo/y_hi: optional error bars
    std::string label;  // may carry PLplot's escapes: #d subscript, #u superscript
    int color = 1;      // index into the report's palette
    Style style = Style::line;
    Marker marker = Marker::disc;
    bool over_points = false;  // a line drawn after the points (a fit through them), not before
};

struct PlotSpec {
    std::string title, xlabel, ylabel;
    bool log_x = false, log_y = false;
    std::vector<PlotSeries> series;
    // An inset in a corner of the plot that holds no data (linear axes; its series are not in
    // the legend).
    std::vector<PlotSeries> inset;
    std::string inset_xlabel, inset_ylabel;
};

// Writes PATH.png and PATH.svg, 85 mm wide at 300 dpi with 8 pt text: the SVG's size in mm,
// the PNG's resolution in its pHYs chunk. Throws std::runtime_error naming the file.
void write_plot(const PlotSpec& spec, const std::string& path_without_extension);

// PNG pictures of a DEM run's slices through the axis (pipeline::DemSlice): each grain's section
// as a disc coloured by speed (one scale for all the run's pictures, its bar in m/s), the walls,
// the base plate with its aperture and the exit plane. Writes DIR/slice_<name>.png; returns the
// paths. Throws std::runtime_error naming a file it could not write.
std::vector<std::string> write_slices(const pipeline::DemRun& run, const std::string& dir);
// The same pictures as the trial's to store (db::store_trial_pictures): named slice_<name>,
// captioned, drawn in a temporary folder that is removed again.
std::vector<db::TrialPicture> slice_pictures(const pipeline::DemRun& run);

struct ReportFiles {
    std::vector<std::string> written;
};

// Writes the campaign's figures and tables into `dir` (created if needed); `per_trial` adds
// one M(t) figure per analysed trial.
ReportFiles write_report(db::Database& db, const pipeline::CampaignRun& run, const std::string& dir,
                         bool per_trial);

}  // namespace siloflux::report
