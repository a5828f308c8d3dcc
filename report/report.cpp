#include "report/report.hpp"
#include "report/numbers.hpp"

#include <fmt/format.h>
#include <plplot.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <mutex>
#include <optional>
#include <random>
#include <sstream>
#include <string_view>
#include <tuple>

#include <nlohmann/json.hpp>
#include "analysis/profiles.hpp"
#include "db/analyses.hpp"
#include "db/catalog.hpp"
#include "pipeline/dem_record.hpp"
#include "pipeline/errors.hpp"

namespace siloflux::report {

namespace fs = std::filesystem;

namespace {

// PLplot keeps its streams in global state: one figure is drawn at a time (a campaign's cases
// store their pictures from several threads).
std::mutex plplot_mutex;

// Palette for colour map 0: white background (PLplot's default is black), black axes.
struct Rgb {
    int r, g, b;
};
const Rgb palette[] = {{255, 255, 255}, {0, 0, 0},      {31, 119, 180},  {214, 39, 40},
                       {44, 160, 44},   {255, 127, 14}, {148, 103, 189}, {140, 86, 75},
                       {127, 127, 127}, {23, 190, 207}, {188, 189, 34},  {227, 119, 194}};
constexpr int palette_size = sizeof palette / sizeof palette[0];

// A colour a meaning, the same in every figure (a PlotSeries' colour: palette index - 1). A grain
// batch keeps its colour from figure to figure (blue, red, green, orange, purple, brown, then
// again), and a law its own (black, grey, cyan, olive, pink), which no grain takes: fitted
// solid, published dashed.
int grain_colour(std::size_t k) { return 1 + static_cast<int>(k % 6); }
int law_colour(analysis::Law law) {
    switch (law) {
        case analysis::Law::exponential:
            return 0;
        case analysis::Law::beverloo:
            return 7;
        case analysis::Law::mankoc:
            return 9;
        case analysis::Law::benyamine:
            return 8;
        case analysis::Law::two_parameter:
            return 10;
    }
    return 0;
}

// A figure for a journal column: 85 mm wide, drawn 1004 pixels wide (300 dpi), text of 2.8 mm
// (8 pt) and lines of at least 0.5 pt, the legend below the plot so that it hides no data and
// takes no width from it. PLplot's cairo and svg drivers size text for 90 dpi whatever the page
// says, so every length in mm is drawn `scale` times larger than the mm it is at 85 mm.
constexpr double page_w_mm = 85, mm_per_inch = 25.4, page_w_px = 1004, driver_dpi = 90;
constexpr double scale = page_w_px / (page_w_mm / mm_per_inch * driver_dpi);
constexpr double px_per_mm = page_w_px / page_w_mm;
constexpr double char_mm = 2.8;    // PLplot's character height: the tick labels' size
constexpr double line_px = 2.5;    // 0.6 pt at 85 mm (PLplot's width unit is a device pixel)
constexpr double series_px = 4.5;  // 1.1 pt
constexpr double legend_row_mm = 1.55 * char_mm;  // room for a sub- and a superscript

struct Tick {
    double w;  // world coordinate (log10 of the value on a log axis)
    std::string text;
};

// The value printed without a float's tail (0.30000000000000004) or an exponent multiplier.
std::string tick_text(double v, double step) {
    if (std::abs(v) < step * 1e-9) return "0";
    int decimals = std::max(0, -static_cast<int>(std::floor(std::log10(step) + 1e-9)));
    if (std::abs(step / std::pow(10.0, -decimals) - std::round(step / std::pow(10.0, -decimals))) >
        1e-6)
        ++decimals;  // a step of 2.5 x 10^k
    if (std::abs(v) >= 1e5 || std::abs(v) < 1e-4) return fmt::format("{:.2g}", v);
    return fmt::format("{:.{}f}", v, decimals);
}

// A nice step of the range for about `n` intervals: 1, 2, 2.5 or 5 times a power of ten.
double nice_step(double range, int n) {
    const double raw = range / n, p = std::pow(10.0, std::floor(std::log10(raw)));
    for (double m : {1.0, 2.0, 2.5, 5.0, 10.0})
        if (m * p >= raw * (1 - 1e-9)) return m * p;
    return 10 * p;
}

std::vector<Tick> linear_ticks(double v0, double v1, bool log, int intervals = 4) {
    std::vector<Tick> out;
    const double step = nice_step(v1 - v0, intervals);
    for (double k = std::ceil(v0 / step - 1e-9); k * step <= v1 * (1 + 1e-12) + 1e-300; k += 1) {
        double v = k * step;
        if (log && v <= 0) continue;
        out.push_back({log ? std::log10(v) : v, tick_text(v, step)});
    }
    // At least three labels an axis: a range just over two steps gets finer ones.
    if (out.size() < 3 && intervals < 8) return linear_ticks(v0, v1, log, 2 * intervals);
    return out;
}

// Labels for an axis from w0 to w1 (world coordinates): every decade on a long log axis, 2-5
// values within one on a short one, 3-6 nice values on a linear one.
std::vector<Tick> axis_ticks(double w0, double w1, bool log) {
    if (!log) return linear_ticks(w0, w1, false);
    const double span = w1 - w0;
    const std::vector<std::vector<double>> sets = {
        {1}, {1, 3}, {1, 2, 5}, {1, 2, 3, 5}, {1, 1.5, 2, 3, 4, 5, 6, 7, 8}};
    std::vector<Tick> best;
    for (const auto& m : sets) {
        if (span >= 3 && m.size() > 1) break;  // a long axis: decades only
        std::vector<Tick> t;
        for (int e = static_cast<int>(std::floor(w0)) - 1; e <= static_cast<int>(std::ceil(w1));
             ++e)
            for (double mm : m) {
                double v = mm * std::pow(10.0, e), w = std::log10(v);
                if (w >= w0 - 1e-9 && w <= w1 + 1e-9) t.push_back({w, fmt::format("{:g}", v)});
            }
        best = t;
        if (t.size() >= 3) break;
    }
    // Less than a few values in reach (a tenth of a decade): nice linear values.
    if (best.size() < 3) best = linear_ticks(std::pow(10.0, w0), std::pow(10.0, w1), true);
    while (best.size() > 7) {
        std::vector<Tick> half;
        for (std::size_t i = 0; i < best.size(); i += 2) half.push_back(best[i]);
        best = half;
    }
    return best;
}

// A marker centred on (x, y), `sx` and `sy` world units a millimetre: drawn as a shape (a
// font's glyph sits a little above its point, by an amount that depends on the font).
constexpr double marker_mm = 1.3;  // a disc's diameter, a square's side
void draw_marker(PlotSeries::Marker m, double x, double y, double sx, double sy) {
    const double rx = 0.5 * marker_mm * sx, ry = 0.5 * marker_mm * sy;
    switch (m) {
        case PlotSeries::Marker::disc:
        case PlotSeries::Marker::circle:
            plarc(x, y, rx, ry, 0, 360, 0, m == PlotSeries::Marker::disc ? 1 : 0);
            return;
        case PlotSeries::Marker::square: {
            PLFLT xs[] = {x - rx, x + rx, x + rx, x - rx}, ys[] = {y - ry, y - ry, y + ry, y + ry};
            plfill(4, xs, ys);
            return;
        }
        case PlotSeries::Marker::triangle: {
            const double k = 1.15;  // the triangle a little larger: its area nearer the disc's
            PLFLT xs[] = {x - k * rx, x + k * rx, x, x - k * rx},
                  ys[] = {y - 0.8 * k * ry, y - 0.8 * k * ry, y + k * ry, y - 0.8 * k * ry};
            plline(4, xs, ys);
            return;
        }
    }
}

// A published law's dashes, 2.2 mm on and 1.3 mm off at 85 mm: visibly dashed under a 1.1 pt
// line (PLplot's own style 2, 0.3 mm on and off, reads as solid). plstyl counts micrometres of
// its 90 dpi page.
constexpr double dash_mm = 2.2, gap_mm = 1.3;
void line_style(PlotSeries::Style st) {
    if (st == PlotSeries::Style::dashed) {
        PLINT mark = static_cast<PLINT>(std::lround(dash_mm * scale * 1000)),
              space = static_cast<PLINT>(std::lround(gap_mm * scale * 1000));
        plstyl(1, &mark, &space);
    } else {
        plstyl(0, nullptr, nullptr);
    }
}

int colour_index(const PlotSeries& s) { return 1 + (s.color % (palette_size - 1)); }

// A rectangle in fractions of the page (x0, x1, y0, y1; y up).
struct Box {
    double x0, x1, y0, y1;
    bool contains(double x, double y) const { return x >= x0 && x <= x1 && y >= y0 && y <= y1; }
};

// The inset: linear axes in `frame` (page fractions), text a tenth smaller (7.2 pt), its title
// above the frame and clear of it.
void draw_inset(const PlotSpec& s, const Box& frame) {
    double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
    for (const auto& ser : s.inset)
        for (std::size_t i = 0; i < ser.x.size(); ++i)
            if (std::isfinite(ser.x[i]) && std::isfinite(ser.y[i])) {
                x0 = std::min(x0, ser.x[i]), x1 = std::max(x1, ser.x[i]);
                y0 = std::min(y0, ser.y[i]), y1 = std::max(y1, ser.y[i]);
            }
    if (!(x1 > x0) || !(y1 > y0)) return;
    plschr(0.9 * char_mm * scale, 1.0);
    plvpor(frame.x0, frame.x1, frame.y0, frame.y1);
    const double px = 0.03 * (x1 - x0), py = 0.06 * (y1 - y0);
    plwind(x0 - px, x1 + px, y0 - py, y1 + py);
    const auto xt = linear_ticks(x0 - px, x1 + px, false),
               yt = linear_ticks(y0 - py, y1 + py, false);
    plcol0(1);
    plwidth(line_px);
    line_style(PlotSeries::Style::line);
    plbox("bcst", xt.size() >= 2 ? xt[1].w - xt[0].w : 0, 2, "bcst",
          yt.size() >= 2 ? yt[1].w - yt[0].w : 0, 2);
    // Every other label: the inset is a third of the plot's width.
    for (std::size_t i = 0; i < xt.size(); i += 2)
        plmtex("b", 1.4, (xt[i].w - x0 + px) / (x1 - x0 + 2 * px), 0.5, xt[i].text.c_str());
    for (std::size_t i = 0; i < yt.size(); i += 2)
        plmtex("lv", 0.5, (yt[i].w - y0 + py) / (y1 - y0 + 2 * py), 1.0, yt[i].text.c_str());
    plmtex("b", 2.7, 0.5, 0.5, s.inset_xlabel.c_str());
    plmtex("t", 1.0, 0.0, 0.0, s.inset_ylabel.c_str());
    for (const auto& ser : s.inset) {
        std::vector<PLFLT> x(ser.x.begin(), ser.x.end()), y(ser.y.begin(), ser.y.end());
        plcol0(colour_index(ser));
        plwidth(series_px);
        line_style(ser.style);
        if (x.size() >= 2) plline(static_cast<PLINT>(x.size()), x.data(), y.data());
        line_style(PlotSeries::Style::line);
        plwidth(line_px);
    }
    plschr(char_mm * scale, 1.0);
}

PlotSpec plot_spec(std::string title, std::string xlabel, std::string ylabel, bool log_x,
                   bool log_y) {
    PlotSpec p;
    p.title = std::move(title);
    p.xlabel = std::move(xlabel);
    p.ylabel = std::move(ylabel);
    p.log_x = log_x;
    p.log_y = log_y;
    return p;
}

int legend_entries(const PlotSpec& s) {
    int n = 0;
    for (const auto& ser : s.series) n += !ser.label.empty();
    return n;
}

// A series' points in the world coordinates of the plot (log10 on a log axis), the unplottable
// ones left out; with the error bars' ends when it has them.
struct WorldPoints {
    std::vector<PLFLT> x, y, lo, hi;
};
WorldPoints world_points(const PlotSpec& s, const PlotSeries& ser) {
    auto tx = [&](double v) { return s.log_x ? std::log10(v) : v; };
    auto ty = [&](double v) { return s.log_y ? std::log10(v) : v; };
    WorldPoints w;
    for (std::size_t i = 0; i < ser.x.size(); ++i) {
        const double a = ser.x[i], b = ser.y[i];
        if (!std::isfinite(a) || !std::isfinite(b) || (s.log_x && a <= 0) || (s.log_y && b <= 0))
            continue;
        w.x.push_back(tx(a));
        w.y.push_back(ty(b));
        if (!ser.y_lo.empty()) {
            w.lo.push_back(ty(std::max(ser.y_lo[i], s.log_y ? 1e-300 : -1e300)));
            w.hi.push_back(ty(ser.y_hi[i]));
        }
    }
    return w;
}

// Where the inset goes: the first of the plot's four corners whose frame, with its labels and
// title around it, covers no data point and no curve (`plot`: the plot's frame in page
// fractions; `world`: its axes' ranges). Empty when every corner holds data.
std::optional<Box> inset_frame(const std::vector<WorldPoints>& pts, const Box& plot,
                               const Box& world, double page_h_mm) {
    const double pw = plot.x1 - plot.x0, ph = plot.y1 - plot.y0;
    // The frame's share of the plot; what its labels take beside it, in page fractions.
    const double fw = 0.36 * pw, fh = 0.30 * ph;
    const double below = 2.6 * 0.9 * char_mm / page_h_mm, above = 1.6 * char_mm / page_h_mm,
                 left = 3.2 * 0.9 * char_mm / page_w_mm, edge = 0.03;
    const Box corners[] = {{plot.x0 + edge * pw + left, plot.x0 + edge * pw + left + fw,
                            plot.y1 - edge * ph - above - fh, plot.y1 - edge * ph - above},
                           {plot.x1 - edge * pw - fw, plot.x1 - edge * pw,
                            plot.y0 + edge * ph + below, plot.y0 + edge * ph + below + fh},
                           {plot.x1 - edge * pw - fw, plot.x1 - edge * pw,
                            plot.y1 - edge * ph - above - fh, plot.y1 - edge * ph - above},
                           {plot.x0 + edge * pw + left, plot.x0 + edge * pw + left + fw,
                            plot.y0 + edge * ph + below, plot.y0 + edge * ph + below + fh}};
    auto page_x = [&](double w) { return plot.x0 + pw * (w - world.x0) / (world.x1 - world.x0); };
    auto page_y = [&](double w) { return plot.y0 + ph * (w - world.y0) / (world.y1 - world.y0); };
    for (const auto& c : corners) {
        const Box taken{c.x0 - left, c.x1 + 0.01, c.y0 - below, c.y1 + above};
        bool free = true;
        for (const auto& p : pts)
            for (std::size_t i = 0; i < p.x.size() && free; ++i) {
                // A point, and the middle of the segment to the next one (a curve's samples
                // can straddle a corner).
                free = !taken.contains(page_x(p.x[i]), page_y(p.y[i]));
                if (free && i + 1 < p.x.size())
                    free = !taken.contains(page_x(0.5 * (p.x[i] + p.x[i + 1])),
                                           page_y(0.5 * (p.y[i] + p.y[i + 1])));
            }
        if (free) return c;
    }
    return std::nullopt;
}

// The legend at the foot of the page, one row a series: its line (dashed as drawn) or its
// marker, then its label. Drawn here rather than by pllegend, which draws dashes in PLplot's
// own style whatever plstyl says, and three markers a row.
void draw_legend(const PlotSpec& s, double legend_mm, double page_h_mm) {
    plvpor(0, 1, 0, 1);
    plwind(0, page_w_mm, 0, page_h_mm);
    const double row_mm = legend_row_mm;
    // Lines and labels, then the markers (the figure's points are drawn last, over everything).
    for (bool markers : {false, true}) {
        int row = 0;
        for (const auto& ser : s.series) {
            if (ser.label.empty()) continue;
            const double y = legend_mm - 1.0 - (row++ + 0.5) * row_mm;
            const bool point = ser.style == PlotSeries::Style::points;
            plcol0(colour_index(ser));
            if (markers) {
                if (point) draw_marker(ser.marker, 7, y, 1, 1);
                continue;
            }
            if (!point) {
                plwidth(series_px);
                line_style(ser.style);
                pljoin(3, y, 11, y);
                line_style(PlotSeries::Style::line);
                plwidth(line_px);
            }
            plcol0(1);
            plptex(13, y, 1, 0, 0, ser.label.c_str());
        }
    }
}

void draw(const PlotSpec& s, const char* device, const std::string& file) {
    // The page: 85 mm wide; the plot 50 mm tall; the legend's rows below it.
    const int rows = legend_entries(s);
    const double legend_mm = rows > 0 ? 2.0 + legend_row_mm * rows : 0;
    const double top_mm = s.title.empty() ? 3 : 3 + 1.8 * char_mm;
    const double plot_mm = 50, under_mm = 4.2 * char_mm;  // tick labels and the axis title
    const double page_h_mm = top_mm + plot_mm + under_mm + legend_mm + 1;
    std::vector<WorldPoints> pts;
    double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
    for (const auto& ser : s.series) {
        pts.push_back(world_points(s, ser));
        const auto& w = pts.back();
        for (std::size_t i = 0; i < w.x.size(); ++i) {
            x0 = std::min(x0, w.x[i]), x1 = std::max(x1, w.x[i]);
            y0 = std::min(y0, w.lo.empty() ? w.y[i] : std::min(w.y[i], w.lo[i]));
            y1 = std::max(y1, w.hi.empty() ? w.y[i] : std::max(w.y[i], w.hi[i]));
        }
    }
    if (!(x1 > x0)) x0 -= s.log_x ? 0.1 : 1, x1 += s.log_x ? 0.1 : 1;
    if (!(y1 > y0)) y0 -= s.log_y ? 0.1 : 1, y1 += s.log_y ? 0.1 : 1;
    const double px = 0.04 * (x1 - x0), py = 0.06 * (y1 - y0);
    double wx0 = x0 - px, wx1 = x1 + px, wy0 = y0 - py, wy1 = y1 + py;
    const double bottom_mm = legend_mm + under_mm;
    // The left margin holds the widest y label (about 0.62 of the height a character) and the
    // axis title beside it.
    auto left_margin = [&](const std::vector<Tick>& yt) {
        std::size_t ylen = 1;
        for (const auto& t : yt) ylen = std::max(ylen, t.text.size());
        return 0.9 + 0.62 * static_cast<double>(ylen);
    };
    const double right_mm = 4;
    auto plot_box = [&](double ylab_disp) {
        return Box{(ylab_disp + 2.4) * char_mm / page_w_mm, 1 - right_mm / page_w_mm,
                   bottom_mm / page_h_mm, 1 - top_mm / page_h_mm};
    };
    // An inset goes in a corner free of data; when none is, the y axis grows upwards (a tenth
    // at a time, to at most twice its height) until one is. Without such a corner it is left
    // out: it is one trial's M(t), and the trial's own figure has it.
    std::optional<Box> inset;
    for (int grow = 0; !s.inset.empty() && grow <= 10 && !inset; ++grow) {
        if (grow > 0) wy1 += (y1 + py - wy0) / 10;
        inset = inset_frame(pts, plot_box(left_margin(axis_ticks(wy0, wy1, s.log_y))),
                            Box{wx0, wx1, wy0, wy1}, page_h_mm);
    }
    const auto xt = axis_ticks(wx0, wx1, s.log_x), yt = axis_ticks(wy0, wy1, s.log_y);
    const double ylab_disp = left_margin(yt);
    const Box plot = plot_box(ylab_disp);

    std::lock_guard lock(plplot_mutex);
    plsdev(device);
    plsfnam(file.c_str());
    plspage(0, 0, static_cast<PLINT>(page_w_px),
            static_cast<PLINT>(std::lround(page_h_mm * px_per_mm)), 0, 0);
    for (int i = 0; i < palette_size; ++i) plscol0(i, palette[i].r, palette[i].g, palette[i].b);
    plscolbg(255, 255, 255);
    plinit();
    plcol0(1);
    plschr(char_mm * scale, 1.0);
    plwidth(line_px);
    pladv(0);
    plvpor(plot.x0, plot.x1, plot.y0, plot.y1);
    plwind(wx0, wx1, wy0, wy1);
    // The frame and ticks from PLplot (a log axis: its decades and the 2-9 between); the
    // numbers are ours, so that a short log axis has them too and no axis gets a multiplier.
    auto opts = [](bool log, const std::vector<Tick>& t) {
        return log ? std::pair{0.0, 0} : std::pair{t.size() >= 2 ? t[1].w - t[0].w : 0.0, 5};
    };
    auto [xstep, xsub] = opts(s.log_x, xt);
    auto [ystep, ysub] = opts(s.log_y, yt);
    plbox(s.log_x ? "bcstl" : "bcst", xstep, xsub, s.log_y ? "bcstl" : "bcst", ystep, ysub);
    for (const auto& t : xt) plmtex("b", 1.5, (t.w - wx0) / (wx1 - wx0), 0.5, t.text.c_str());
    for (const auto& t : yt) plmtex("lv", 0.6, (t.w - wy0) / (wy1 - wy0), 1.0, t.text.c_str());
    plmtex("b", 3.1, 0.5, 0.5, s.xlabel.c_str());
    plmtex("l", ylab_disp + 1.2, 0.5, 0.5, s.ylabel.c_str());
    if (!s.title.empty()) plmtex("t", 1.3, 0.5, 0.5, s.title.c_str());
    // World units a millimetre on the page, for the markers.
    const double mm_x = (wx1 - wx0) / ((plot.x1 - plot.x0) * page_w_mm),
                 mm_y = (wy1 - wy0) / ((plot.y1 - plot.y0) * page_h_mm);
    // The curves, the inset and the legend first, then the points and their error bars over
    // them: no curve hides a measurement (but a fit through them, drawn last).
    auto curves = [&](bool over_points) {
        for (std::size_t k = 0; k < s.series.size(); ++k) {
            const auto& ser = s.series[k];
            const auto& w = pts[k];
            if (ser.style == PlotSeries::Style::points || ser.over_points != over_points ||
                w.x.size() < 2)
                continue;
            plcol0(colour_index(ser));
            line_style(ser.style);
            plwidth(series_px);
            plline(static_cast<PLINT>(w.x.size()), w.x.data(), w.y.data());
            line_style(PlotSeries::Style::line);
            plwidth(line_px);
        }
    };
    curves(false);
    if (inset) draw_inset(s, *inset);
    if (rows > 0) draw_legend(s, legend_mm, page_h_mm);
    plvpor(plot.x0, plot.x1, plot.y0, plot.y1);
    plwind(wx0, wx1, wy0, wy1);
    plwidth(line_px);
    for (std::size_t k = 0; k < s.series.size(); ++k) {
        const auto& ser = s.series[k];
        auto& w = pts[k];
        if (ser.style != PlotSeries::Style::points) continue;
        plcol0(colour_index(ser));
        if (!w.lo.empty())
            plerry(static_cast<PLINT>(w.x.size()), w.x.data(), w.lo.data(), w.hi.data());
        for (std::size_t i = 0; i < w.x.size(); ++i)
            draw_marker(ser.marker, w.x[i], w.y[i], mm_x, mm_y);
    }
    curves(true);
    plend1();
}

// A group's DEM aperture fields, from its simulated trials' records (method dem): the mean and
// standard error over the trials of <u_z>_A / sqrt(gD), u_c / sqrt(gD) and <phi>_A.
struct DemGroup {
    std::string grain;
    double D_m = 0, d_m = 0, ratio = 0;
    double uz = 0, uz_se = 0, uc = 0, uc_se = 0, phi = 0, phi_se = 0;
    double covariance_error = NAN;  // the trials' mean, when their records have it
    int n = 0;
    // The radial profiles, bin by bin the mean over the trials (bins of d/2 at r = m d/2).
    std::vector<double> r_m, phi_r, u_r_m_s;
};

std::pair<double, double> mean_se(const std::vector<double>& v) {
    double m = 0, ss = 0;
    for (double x : v) m += x;
    m /= static_cast<double>(v.size());
    for (double x : v) ss += (x - m) * (x - m);
    const double n = static_cast<double>(v.size());
    return {m, v.size() > 1 ? std::sqrt(ss / (n - 1) / n) : 0.0};
}

std::vector<DemGroup> dem_groups(db::Database& db, const analysis::CampaignResult& r) {
    std::vector<DemGroup> out;
    for (const auto& g : r.groups) {
        std::vector<double> uz, uc, phi, cov;
        std::vector<double> r_m, phi_r, u_r;
        int profiles = 0;
        for (auto id : g.trial_ids) {
            std::optional<pipeline::DemRecord> rec;
            for (const auto& a : db::trial_analysis_records(db, id)) {
                if (a.method != "dem") continue;
                try {
                    rec = pipeline::DemRecord::from_json(
                        nlohmann::json::parse(a.results_json, nullptr, false));
                } catch (const pipeline::BadInput&) {  // a record from before the fields were
                    rec.reset();                       // written: not a DEM point
                }
            }
            if (!rec) continue;
            const auto& ap = rec->aperture;
            // <u_z>_A: the phase average (S.III's <v>), as the paper plots it.
            if (!std::isfinite(ap.u_phase_A_over_sqrt_gD) || !std::isfinite(ap.phi_A)) continue;
            uz.push_back(ap.u_phase_A_over_sqrt_gD);
            phi.push_back(ap.phi_A);
            if (ap.u_centre_over_sqrt_gD && std::isfinite(*ap.u_centre_over_sqrt_gD))
                uc.push_back(*ap.u_centre_over_sqrt_gD);
            if (ap.covariance_error && std::isfinite(*ap.covariance_error))
                cov.push_back(*ap.covariance_error);
            // The profiles of the group's trials share their bins (one D, one d).
            if (!ap.r_m.empty() && ap.phi_r.size() == ap.r_m.size() &&
                ap.u_r_m_s.size() == ap.r_m.size() && (profiles == 0 || ap.r_m == r_m)) {
                if (profiles == 0) {
                    r_m = ap.r_m;
                    phi_r.assign(r_m.size(), 0.0);
                    u_r.assign(r_m.size(), 0.0);
                }
                for (std::size_t b = 0; b < r_m.size(); ++b)
                    phi_r[b] += ap.phi_r[b], u_r[b] += ap.u_r_m_s[b];
                ++profiles;
            }
        }
        if (uz.empty()) continue;
        DemGroup d;
        d.grain = g.grain;
        d.D_m = g.D_m;
        d.d_m = g.d_m;
        d.ratio = g.ratio();
        if (!cov.empty()) d.covariance_error = mean_se(cov).first;
        for (std::size_t b = 0; b < r_m.size(); ++b) {
            d.r_m.push_back(r_m[b]);
            d.phi_r.push_back(phi_r[b] / profiles);
            d.u_r_m_s.push_back(u_r[b] / profiles);
        }
        d.n = static_cast<int>(uz.size());
        std::tie(d.uz, d.uz_se) = mean_se(uz);
        std::tie(d.phi, d.phi_se) = mean_se(phi);
        if (!uc.empty())
            std::tie(d.uc, d.uc_se) = mean_se(uc);
        else
            d.uc = d.uc_se = NAN;
        out.push_back(d);
    }
    return out;
}

bool is_dem_group(const std::vector<DemGroup>& dem, const analysis::Group& g) {
    return std::any_of(dem.begin(), dem.end(),
                       [&](const DemGroup& d) { return d.grain == g.grain && d.D_m == g.D_m; });
}

void draw_slice(const pipeline::DemSlice& sl, const sim::dem::SiloConfig& c, double vmax,
                double z_top, const std::string& file) {
    // In mm: the silo from wall to wall, from below the exit plane to the top of the fill.
    const double R = 500 * c.silo_d_m, D2 = 500 * c.D_m, d = 1000 * c.d_m;
    const double zx = 1000 * c.exit_z(), x0 = -R - 0.5 * d, x1 = R + 0.5 * d, z0 = zx - d,
                 z1 = 1000 * z_top + d;
    const double left_mm = 4.5 * char_mm, bar_mm = 24, top_mm = 3 + 1.8 * char_mm,
                 bottom_mm = 4.5 * char_mm;
    const double plot_w = page_w_mm - left_mm - bar_mm;
    const double plot_h = std::min(170.0, plot_w * (z1 - z0) / (x1 - x0));
    const double page_h_mm = top_mm + plot_h + bottom_mm;
    std::lock_guard lock(plplot_mutex);
    plsdev("pngcairo");
    plsfnam(file.c_str());
    plspage(0, 0, static_cast<PLINT>(page_w_px),
            static_cast<PLINT>(std::lround(page_h_mm * px_per_mm)), 0, 0);
    for (int i = 0; i < palette_size; ++i) plscol0(i, palette[i].r, palette[i].g, palette[i].b);
    plscolbg(255, 255, 255);
    // Speed from slow (blue) to fast (red) through pale yellow.
    const PLFLT pos[] = {0, 0.5, 1}, red[] = {0.15, 0.95, 0.75}, green[] = {0.25, 0.85, 0.1},
                blue[] = {0.7, 0.45, 0.1};
    plscmap1n(64);
    plscmap1l(1, 3, pos, red, green, blue, nullptr);
    plinit();
    pladv(0);
    plschr(char_mm * scale, 1.0);
    plwidth(line_px);
    // Equal scales on both axes: the silo's true shape.
    plvpas(left_mm / page_w_mm, 1 - bar_mm / page_w_mm, bottom_mm / page_h_mm,
           1 - top_mm / page_h_mm, (z1 - z0) / (x1 - x0));
    plwind(x0, x1, z0, z1);
    const auto xt = linear_ticks(x0, x1, false), zt = linear_ticks(z0, z1, false);
    plcol0(1);
    plbox("bcst", xt.size() >= 2 ? xt[1].w - xt[0].w : 0, 2, "bcst",
          zt.size() >= 2 ? zt[1].w - zt[0].w : 0, 2);
    for (const auto& t : xt) plmtex("b", 1.5, (t.w - x0) / (x1 - x0), 0.5, t.text.c_str());
    for (const auto& t : zt) plmtex("lv", 0.6, (t.w - z0) / (z1 - z0), 1.0, t.text.c_str());
    plmtex("b", 3.1, 0.5, 0.5, "x (mm), slice y = 0");
    plmtex("l", 3.6, 0.5, 0.5, "z (mm)");
    plmtex("t", 1.0, 0.5, 0.5,
           fmt::format("t = {:.2f} s after the opening ({})", sl.t_s, sl.name).c_str());
    for (std::size_t i = 0; i < sl.x.size(); ++i) {
        plcol1(vmax > 0 ? std::clamp(sl.speed[i] / vmax, 0.0, 1.0) : 0.0);
        const double rr = 1000 * sl.r[i];
        plarc(1000 * sl.x[i], 1000 * sl.z[i], rr, rr, 0, 360, 0, 1);
    }
    // The walls, the plate with its aperture (thick), the exit plane (dashed).
    plcol0(1);
    plwidth(2 * series_px);
    pljoin(-R, 0, -R, z1);
    pljoin(R, 0, R, z1);
    pljoin(-R, 0, -D2, 0);
    pljoin(D2, 0, R, 0);
    plwidth(line_px);
    pllsty(2);
    pljoin(-R, zx, R, zx);
    pllsty(1);
    // The colour bar, to the right: 64 shades from 0 to vmax, labelled in m/s.
    const double bx0 = 1 - (bar_mm - 3) / page_w_mm, bx1 = bx0 + 3.5 / page_w_mm;
    plvpor(bx0, bx1, bottom_mm / page_h_mm, 1 - top_mm / page_h_mm);
    const double vtop = vmax > 0 ? vmax : 1;
    plwind(0, 1, 0, vtop);
    for (int k = 0; k < 64; ++k) {
        PLFLT bxs[] = {0, 1, 1, 0};
        PLFLT bys[] = {vtop * k / 64, vtop * k / 64, vtop * (k + 1) / 64, vtop * (k + 1) / 64};
        plcol1((k + 0.5) / 64);
        plfill(4, bxs, bys);
    }
    plcol0(1);
    plbox("bc", 0, 0, "bc", 0, 0);
    for (const auto& t : linear_ticks(0, vtop, false))
        plmtex("rv", 0.5, t.w / vtop, 0.0, t.text.c_str());
    plmtex("r", 4.8, 0.5, 0.5, "speed (m/s)");
    plend1();
}

std::string read_bytes(const std::string& file) {
    std::ifstream f(file, std::ios::binary);
    std::ostringstream b;
    b << f.rdbuf();
    if (!f) throw std::runtime_error(fmt::format("cannot read {}", file));
    return b.str();
}
void write_bytes(const std::string& file, const std::string& bytes) {
    std::ofstream f(file, std::ios::binary | std::ios::trunc);
    f << bytes;
    if (!f) throw std::runtime_error(fmt::format("cannot write {}", file));
}

// Whether a PNG has a chunk of this type before its image data (chunk by chunk: length, type,
// data, CRC).
bool png_has_chunk(const std::string& png, const char* type) {
    for (std::size_t at = 8; at + 8 <= png.size();) {
        std::uint32_t len = 0;
        for (int k = 0; k < 4; ++k) len = (len << 8) | static_cast<unsigned char>(png[at + k]);
        if (png.compare(at + 4, 4, type) == 0) return true;
        if (png.compare(at + 4, 4, "IDAT") == 0) return false;
        at += 12 + std::size_t{len};
    }
    return false;
}

// The PNG's resolution, 300 dpi, in a pHYs chunk after its IHDR (the PNG specification, 11.3.5.3):
// cairo writes none, and without it LaTeX, Word and Inkscape take 72 or 96 dpi and place an
// 85 mm figure 27 to 35 cm wide.
void set_png_dpi(const std::string& file) {
    const std::string png = read_bytes(file);
    constexpr std::size_t ihdr_end =
        8 + 4 + 4 + 13 + 4;  // signature, IHDR's length, type, data, CRC
    if (png.size() < ihdr_end || png.compare(12, 4, "IHDR") != 0)
        throw std::runtime_error(fmt::format("PLplot wrote {} without a PNG header", file));
    if (png_has_chunk(png, "pHYs")) return;
    const auto ppm = static_cast<std::uint32_t>(std::lround(300 / 0.0254));  // 11811 per metre
    std::string chunk = "pHYs";
    for (int k = 0; k < 2; ++k)
        for (int sh = 24; sh >= 0; sh -= 8) chunk += static_cast<char>((ppm >> sh) & 0xffU);
    chunk += '\x01';  // the unit: the metre
    const auto crc = static_cast<std::uint32_t>(crc32(crc32(0, nullptr, 0),
                                                      reinterpret_cast<const Bytef*>(chunk.data()),
                                                      static_cast<uInt>(chunk.size())));
    std::string out = png.substr(0, ihdr_end) + std::string("\0\0\0\x09", 4) + chunk;
    for (int sh = 24; sh >= 0; sh -= 8) out += static_cast<char>((crc >> sh) & 0xffU);
    out += png.substr(ihdr_end);
    write_bytes(file, out);
}

// The SVG's size in millimetres: PLplot's driver gives its pixels as points (1004pt, 354 mm).
// The viewBox keeps the drawing's coordinates, so only the two attributes change.
void set_svg_size(const std::string& file) {
    std::string svg = read_bytes(file);
    const auto root = svg.find("<svg");
    const auto root_end = svg.find('>', root);
    if (root == std::string::npos || root_end == std::string::npos)
        throw std::runtime_error(fmt::format("PLplot wrote {} without an <svg> element", file));
    for (const char* attr : {"width=\"", "height=\""}) {
        const auto at = svg.find(attr, root);
        if (at == std::string::npos || at > root_end)
            throw std::runtime_error(fmt::format("{}: the <svg> element has no {}", file, attr));
        const auto v0 = at + std::strlen(attr), v1 = svg.find('"', v0);
        const double px = std::strtod(svg.substr(v0, v1 - v0).c_str(), nullptr);
        svg.replace(v0, v1 - v0, fmt::format("{:.2f}mm", px / px_per_mm));
    }
    write_bytes(file, svg);
}

}  // namespace

std::vector<std::string> write_slices(const pipeline::DemRun& run, const std::string& dir) {
    std::error_code ec;
    fs::create_directories(dir, ec);
    double vmax = 0, z_top = 0;
    for (const auto& sl : run.slices)
        for (std::size_t i = 0; i < sl.x.size(); ++i) {
            vmax = std::max(vmax, sl.speed[i]);
            z_top = std::max(z_top, sl.z[i] + sl.r[i]);
        }
    std::vector<std::string> out;
    for (const auto& sl : run.slices) {
        auto file = (fs::path(dir) / fmt::format("slice_{}.png", sl.name)).string();
        draw_slice(sl, run.config, vmax, z_top, file);
        if (!fs::exists(file, ec) || fs::file_size(file, ec) == 0)
            throw std::runtime_error(fmt::format("PLplot did not write {}", file));
        set_png_dpi(file);
        out.push_back(file);
    }
    return out;
}

std::vector<db::TrialPicture> slice_pictures(const pipeline::DemRun& run) {
    std::random_device rd;
    const auto dir = fs::temp_directory_path() / fmt::format("siloflux-slices-{:x}", rd());
    struct Remove {
        fs::path p;
        ~Remove() {
            std::error_code ec;
            fs::remove_all(p, ec);
        }
    } remove{dir};
    const auto files = write_slices(run, dir.string());
    std::vector<db::TrialPicture> out;
    for (std::size_t k = 0; k < files.size(); ++k) {
        const auto& sl = run.slices[k];
        db::TrialPicture p;
        p.name = "slice_" + sl.name;
        const std::string when = sl.name == "opening" ? "At the opening"
                                 : sl.name == "mid"   ? "Mid-discharge"
                                 : sl.name == "end"   ? "At the end of the run"
                                                      : sl.name;
        p.caption = fmt::format(
            "{} (t = {:.2f} s): the grains in a slice through the axis, coloured by speed", when,
            sl.t_s);
        p.t_s = sl.t_s;
        p.png = read_bytes(files[k]);
        out.push_back(std::move(p));
    }
    return out;
}

void write_plot(const PlotSpec& spec, const std::string& base) {
    // The SVG from PLplot's own driver: its text stays text (cairo's draws glyphs as paths), so
    // a journal's editor can change it, and a test can read it.
    for (auto [dev, ext] : {std::pair{"pngcairo", ".png"}, std::pair{"svg", ".svg"}}) {
        std::string file = base + ext;
        draw(spec, dev, file);
        std::error_code ec;
        if (!fs::exists(file, ec) || fs::file_size(file, ec) == 0)
            throw std::runtime_error(fmt::format("PLplot did not write {}", file));
        if (ext == std::string_view(".png"))
            set_png_dpi(file);
        else
            set_svg_size(file);
    }
}

namespace {

// One campaign's report, a figure a function: what the figures share (the database, the
// campaign, the folder, the grain batches in order, the DEM groups, the range of D/d) and the
// files written so far.
class ReportWriter {
  public:
    ReportWriter(db::Database& db, const pipeline::CampaignRun& run, std::string dir)
        : db_(db), run_(run), r_(run.result), dir_(std::move(dir)) {}

    // Per trial: M(t) with the window and the fit (the paper's Fig. 2 inset).
    void trial_figures();
    // The campaign's figures and table; only for a campaign with groups.
    void campaign_figures();
    ReportFiles files() && { return std::move(out_); }

  private:
    void fig2_flux_vs_D();
    void fig3c_phi_vs_ratio();
    void fig3a_uz_vs_ratio();
    void figS3_uc_uz_vs_ratio();
    void figS4_phi_vs_ratio();
    void fig3b_phi_vs_x();
    void figS2_uz_vs_r();
    void fig_F_vs_ratio(bool all_laws);
    void parameter_table();
    void dem_table();
    // The DEM groups of one grain batch with profiles, by D/d: at most `most`, evenly spread
    // over them with the smallest and the largest D/d (a figure of profiles stays readable,
    // a colour each).
    std::vector<const DemGroup*> dem_of(const std::string& grain, std::size_t most = 10) const {
        std::vector<const DemGroup*> all;
        for (const auto& g : dem_)
            if (g.grain == grain && !g.r_m.empty()) all.push_back(&g);
        std::sort(all.begin(), all.end(),
                  [](const DemGroup* a, const DemGroup* b) { return a->ratio < b->ratio; });
        if (all.size() <= most) return all;
        std::vector<const DemGroup*> out;
        for (std::size_t i = 0; i < most; ++i)
            out.push_back(all[i * (all.size() - 1) / (most - 1)]);
        return out;
    }
    // One series a DEM group of the batch (open circles, a colour each by D/d): the point of
    // bin b, if any, from `point(group, b)` as (x, y).
    template <class P>
    void profile_series(PlotSpec& p, const std::vector<const DemGroup*>& groups, P point) const {
        int k = 0;
        for (const auto* g : groups) {
            PlotSeries s;
            s.label = fmt::format("D/d = {:.3g}", g->ratio);
            s.color = 1 + k++ % 10;
            s.style = PlotSeries::Style::points;
            s.marker = PlotSeries::Marker::circle;
            for (std::size_t b = 0; b < g->r_m.size(); ++b)
                if (auto xy = point(*g, b)) {
                    s.x.push_back(xy->first);
                    s.y.push_back(xy->second);
                }
            if (!s.x.empty()) p.series.push_back(s);
        }
    }
    // "Packing profiles (DEM), glass-1.15"; "glass-1.15 (DEM): 10 of 29 D" when not all of the
    // batch's apertures are drawn (the axes say what is drawn).
    std::string profiles_title(const char* what, const std::string& grain) const {
        const auto shown = dem_of(grain).size(), all = dem_of(grain, dem_.size()).size();
        return shown == all ? fmt::format("{} (DEM), {}", what, grain)
                            : fmt::format("{} (DEM): {} of {} D", grain, shown, all);
    }
    // A figure's name for one grain batch: NAME_GRAIN, the grain's name kept to [A-Za-z0-9.-].
    static std::string per_grain_name(const std::string& name, const std::string& grain) {
        std::string g = grain;
        for (char& ch : g)
            if (!std::isalnum(static_cast<unsigned char>(ch)) && ch != '.' && ch != '-') ch = '_';
        return name + "_" + g;
    }

    // Draws `p` as NAME.png and NAME.svg in the folder.
    void figure(const PlotSpec& p, const std::string& name) {
        const auto base = (fs::path(dir_) / name).string();
        write_plot(p, base);
        out_.written.push_back(base + ".png");
        out_.written.push_back(base + ".svg");
    }
    void table(const std::string& name, const std::string& text) {
        const auto path = (fs::path(dir_) / name).string();
        std::ofstream f(path);
        f << text;
        if (!f) throw std::runtime_error(fmt::format("cannot write {}", path));
        out_.written.push_back(path);
    }
    // One point series per grain batch: x(group), and (value, standard error) for the error
    // bars.
    // `keep` chooses the groups, `suffix` and `marker` tell this series from a grain's others.
    template <class X, class Y, class K>
    void per_grain(PlotSpec& p, X x_of, Y y_of, K keep, const std::string& suffix = "",
                   PlotSeries::Marker marker = PlotSeries::Marker::disc) const {
        for (std::size_t k = 0; k < grains_.size(); ++k) {
            PlotSeries s;
            s.label = grains_[k] + suffix;
            s.color = colour_.at(grains_[k]);
            s.marker = marker;
            s.style = PlotSeries::Style::points;
            for (const auto& g : r_.groups) {
                if (g.grain != grains_[k] || !keep(g)) continue;
                auto [y, se] = y_of(g);
                s.x.push_back(x_of(g));
                s.y.push_back(y);
                s.y_lo.push_back(y - se);
                s.y_hi.push_back(y + se);
            }
            if (!s.x.empty()) p.series.push_back(s);
        }
    }
    template <class X, class Y>
    void per_grain(PlotSpec& p, X x_of, Y y_of) const {
        per_grain(p, x_of, y_of, [](const analysis::Group&) { return true; });
    }
    // The DEM groups of each grain batch, as (value, standard error) against D/d: open markers,
    // the grain's colour.
    template <class Y>
    void dem_series(PlotSpec& p, Y y_of, const std::string& suffix,
                    PlotSeries::Marker marker = PlotSeries::Marker::circle) const {
        for (std::size_t k = 0; k < grains_.size(); ++k) {
            PlotSeries s;
            s.label = grains_[k] + suffix;
            s.color = colour_.at(grains_[k]);
            s.style = PlotSeries::Style::points;
            s.marker = marker;
            for (const auto& g : dem_) {
                if (g.grain != grains_[k]) continue;
                auto [y, se] = y_of(g);
                if (!std::isfinite(y)) continue;  // (u_c of records that lack it: no point)
                s.x.push_back(g.ratio);
                s.y.push_back(y);
                s.y_lo.push_back(y - se);
                s.y_hi.push_back(y + se);
            }
            if (!s.x.empty()) p.series.push_back(s);
        }
    }
    // A curve of D/d over the campaign's range.
    template <class F>
    PlotSeries line_of(const std::string& label, int color, PlotSeries::Style style, F f) const {
        PlotSeries s;
        s.label = label;
        s.color = color;
        s.style = style;
        for (double x : analysis::log_spaced(std::max(1.05, xmin_ * 0.9), xmax_ * 1.1, 120)) {
            s.x.push_back(x);
            s.y.push_back(f(x));
        }
        return s;
    }
    // A flux law's F over the campaign's range of D/d.
    PlotSeries law_line(analysis::Law law, const std::vector<double>& params,
                        const std::string& label, int color, PlotSeries::Style style) const {
        PlotSeries s;
        s.label = label;
        s.color = color;
        s.style = style;
        auto c = analysis::law_curve(law, params, r_.phi_b, r_.phi_ff.value,
                                     std::max(1.05, xmin_ * 0.9), xmax_ * 1.1, 120);
        s.x = std::move(c.ratio);
        s.y = std::move(c.F);
        return s;
    }

    db::Database& db_;
    const pipeline::CampaignRun& run_;
    const analysis::CampaignResult& r_;
    std::string dir_;
    ReportFiles out_;
    std::vector<std::string> grains_;    // the campaign's grain batches, finest first
    std::map<std::string, int> colour_;  // a batch's colour: its place in the catalog
    std::vector<DemGroup> dem_;
    double xmin_ = 1e9, xmax_ = 0;
    // The fits to the DEM's fields (End Matter, S.IV, S.V), made once for figures and table.
    analysis::ApertureFit wall_fit_, average_fit_, beta_fit_;
    void fit_dem_fields();
};

void ReportWriter::trial_figures() {
    for (const auto& a : run_.trials) {
        if (!a.flux.ok) continue;
        auto s = db::load_samples(db_, a.trial.id);
        PlotSeries all, win, fit;
        all.label = "M(t)";
        all.color = 7;
        win.label = fmt::format("{} window", analysis::to_string(a.flux.rule));
        win.color = 1;
        win.style = PlotSeries::Style::points;
        fit.label = fmt::format("Q = {} kg/s", value_with_error(a.flux.Q_kg_s, a.flux.Q_se_kg_s));
        fit.color = 2;
        fit.over_points = true;
        // The window's flowing segments, each with the analysis's line: a stop in the window is
        // a gap, without window points or line.
        const auto& segs = a.flux.segments;
        const auto m_kg = pipeline::masses_kg(s, a.trial.id);
        for (std::size_t i = 0; i < s.t_s.size(); ++i) {
            const double kg = m_kg[i];
            all.x.push_back(s.t_s[i]);
            all.y.push_back(kg);
            if (std::any_of(segs.begin(), segs.end(), [&](const auto& g) {
                    return s.t_s[i] >= g.t0_s && s.t_s[i] <= g.t1_s;
                })) {
                win.x.push_back(s.t_s[i]);
                win.y.push_back(kg);
            }
        }
        // The window's readings as 60 markers at most, evenly spread: a marker a reading would
        // be a solid band 1.3 mm wide (the grey line has them all).
        if (const std::size_t step = win.x.size() / 60 + 1; step > 1) {
            PlotSeries thin = win;
            thin.x.clear(), thin.y.clear();
            for (std::size_t i = 0; i < win.x.size(); i += step) {
                thin.x.push_back(win.x[i]);
                thin.y.push_back(win.y[i]);
            }
            win = std::move(thin);
        }
        std::vector<PlotSeries> series{all, win};
        for (const auto& g : segs) {
            PlotSeries line = fit;
            if (series.size() > 2) line.label.clear();  // one legend entry
            for (double t : {g.t0_s, g.t1_s}) {
                line.x.push_back(t);
                line.y.push_back(g.intercept_kg + a.flux.Q_kg_s * t);
            }
            series.push_back(line);
        }
        auto p = plot_spec(fmt::format("trial {} ({}, {})", a.trial.id,
                                       a.trial.grain.empty() ? "-" : a.trial.grain,
                                       a.trial.aperture.empty() ? "-" : a.trial.aperture),
                           "t (s)", "M (kg)", false, false);
        p.series = series;
        figure(p, fmt::format("trial-{}", a.trial.id));
    }
}

void ReportWriter::campaign_figures() {
    // The catalog's order (by d, then name) gives each batch its colour, the same in every
    // figure and in every report of this database however its campaign is chosen.
    const auto catalog = db::list_grains(db_);
    for (std::size_t k = 0; k < catalog.size(); ++k) {
        colour_[catalog[k].name] = grain_colour(k);
        for (const auto& g : r_.groups)
            if (g.grain == catalog[k].name) {
                grains_.push_back(g.grain);
                break;
            }
    }
    for (const auto& g : r_.groups)  // (a campaign's grains are in the catalog)
        if (colour_.emplace(g.grain, grain_colour(colour_.size())).second)
            grains_.push_back(g.grain);
    for (const auto& g : r_.groups)
        xmin_ = std::min(xmin_, g.ratio()), xmax_ = std::max(xmax_, g.ratio());
    // The DEM's aperture fields, group by group (the simulated trials' records).
    dem_ = dem_groups(db_, r_);
    fig2_flux_vs_D();
    fig3c_phi_vs_ratio();
    if (!dem_.empty()) {
        fit_dem_fields();
        fig3a_uz_vs_ratio();
        fig3b_phi_vs_x();
        figS2_uz_vs_r();
        figS3_uc_uz_vs_ratio();
        figS4_phi_vs_ratio();
    }
    fig_F_vs_ratio(false);
    fig_F_vs_ratio(true);
    parameter_table();
    if (!dem_.empty()) dem_table();
}

void ReportWriter::fit_dem_fields() {
    std::vector<analysis::PackingProfile> profiles;
    std::vector<double> ratio, phi, uz;
    for (const auto& g : dem_) {
        if (!g.r_m.empty()) profiles.push_back({g.D_m, g.d_m, g.r_m, g.phi_r});
        ratio.push_back(g.ratio);
        phi.push_back(g.phi);
        uz.push_back(g.uz);
    }
    wall_fit_ = analysis::fit_wall_normal_packing(profiles);
    average_fit_ = analysis::fit_packing_average(ratio, phi);
    beta_fit_ = analysis::fit_velocity_ratio(ratio, uz);
}

// Fig. 3b / S5(e): each aperture's packing profile in wall-normal coordinates x/d = (R - r)/d,
// a figure per grain batch, with the joint fit phi_ff [1 - exp(-x/l)] over all DEM groups.
void ReportWriter::fig3b_phi_vs_x() {
    for (const auto& grain : grains_) {
        const auto groups = dem_of(grain);
        if (groups.empty()) continue;
        auto p = plot_spec(profiles_title("Packing profiles", grain), "x/d = (D/2 \u2212 r)/d",
                           "\u03c6", false, false);
        double xmax = 0;
        profile_series(p, groups, [&](const DemGroup& g, std::size_t b) {
            const double x = (g.D_m / 2 - analysis::bin_centroid(g.r_m[b], g.d_m, g.D_m)) / g.d_m;
            if (!(x > 0) || !std::isfinite(g.phi_r[b]))
                return std::optional<std::pair<double, double>>();
            xmax = std::max(xmax, x);
            return std::optional(std::pair{x, g.phi_r[b]});
        });
        if (wall_fit_.ok) {
            PlotSeries fit;
            fit.label = fmt::format("fit: \u03c6#dff#u = {:.3f}, \u2113 = {:.2f} d",
                                    wall_fit_.params[0], wall_fit_.params[1]);
            fit.color = 0;
            for (int i = 0; i <= 120; ++i) {
                const double x = xmax * 1.02 * i / 120.0;
                fit.x.push_back(x);
                fit.y.push_back(wall_fit_.params[0] * (1 - std::exp(-x / wall_fit_.params[1])));
            }
            p.series.push_back(fit);
        }
        figure(p, per_grain_name("fig3b_phi_vs_x", grain));
    }
}

// Fig. S2: each aperture's velocity profile u_z(r)/sqrt(gD) against r/R, a figure per grain
// batch, with the free-fall model (5/4) [1 - (r/R)^2]^(1/4).
void ReportWriter::figS2_uz_vs_r() {
    for (const auto& grain : grains_) {
        const auto groups = dem_of(grain);
        if (groups.empty()) continue;
        auto p = plot_spec(profiles_title("Velocity profiles", grain), "r/R",
                           "u#dz#u(r) / \u221a(gD)", false, false);
        profile_series(p, groups, [](const DemGroup& g, std::size_t b) {
            if (!std::isfinite(g.u_r_m_s[b])) return std::optional<std::pair<double, double>>();
            const double R = g.D_m / 2, v = std::sqrt(analysis::g_m_s2 * g.D_m);
            return std::optional(
                std::pair{analysis::bin_centroid(g.r_m[b], g.d_m, g.D_m) / R, g.u_r_m_s[b] / v});
        });
        PlotSeries model;
        model.label = "(5/4) [1 \u2212 (r/R)#u2#d]#u1/4#d (free fall)";
        model.color = 0;
        model.style = PlotSeries::Style::dashed;
        for (int i = 0; i <= 200; ++i) {
            const double u = i / 200.0;
            model.x.push_back(u);
            model.y.push_back(1.25 * std::pow(1 - u * u, 0.25));
        }
        p.series.push_back(model);
        figure(p, per_grain_name("figS2_uz_vs_r", grain));
    }
}

// Fig. 2: Q vs D for every grain, with Q_ff, and an inset of one trial's M(t).
void ReportWriter::fig2_flux_vs_D() {
    auto p = plot_spec("Mass flux", "D (mm)", "Q (kg/s)", true, true);
    // Written with PLplot's escapes: #d lowers a subscript, #u raises it back.
    double Dmin = 1e9, Dmax = 0, rho = 0;
    per_grain(
        p, [](const analysis::Group& g) { return g.D_m * 1000; },
        [](const analysis::Group& g) {
            return std::pair{g.Q_mean, g.Q_se};
        });
    for (const auto& g : r_.groups) {
        Dmin = std::min(Dmin, g.D_m);
        Dmax = std::max(Dmax, g.D_m);
        rho += g.rho_kg_m3;
    }
    rho /= static_cast<double>(r_.groups.size());
    PlotSeries ff;
    ff.label = fmt::format("Q#dff#u, \u03c6#dff#u = {:.3f}", r_.phi_ff.value);
    ff.color = 0;
    for (double D : analysis::log_spaced(Dmin, Dmax, 50)) {
        ff.x.push_back(D * 1000);
        ff.y.push_back(analysis::free_fall_flux_kg_s(D, rho, r_.phi_ff.value));
    }
    p.series.push_back(ff);
    // The inset: M(t) of the trial nearest D = 20 mm, its window's line over it.
    const pipeline::TrialAnalysis* pick = nullptr;
    for (const auto& a : run_.trials)
        if (a.flux.ok && a.trial.D_mm &&
            (!pick || std::abs(*a.trial.D_mm - 20) < std::abs(*pick->trial.D_mm - 20)))
            pick = &a;
    if (pick) {
        auto smp = db::load_samples(db_, pick->trial.id);
        const auto m_kg = pipeline::masses_kg(smp, pick->trial.id);
        PlotSeries m, fit;
        m.color = 7;
        for (std::size_t i = 0; i < smp.t_s.size();
             i += std::max<std::size_t>(1, smp.t_s.size() / 400)) {
            m.x.push_back(smp.t_s[i]);
            m.y.push_back(m_kg[i]);
        }
        fit.color = 2;
        for (const auto& g : pick->flux.segments)
            for (double t : {g.t0_s, g.t1_s}) {
                fit.x.push_back(t);
                fit.y.push_back(g.intercept_kg + pick->flux.Q_kg_s * t);
            }
        p.inset = {m, fit};
        p.inset_xlabel = "t (s)";
        p.inset_ylabel = fmt::format("M (kg), D = {:g} mm", *pick->trial.D_mm);
    }
    figure(p, "fig2_flux_vs_D");
}

// Fig. 3c: <phi>_A vs D/d, with phi_ff.
void ReportWriter::fig3c_phi_vs_ratio() {
    auto p = plot_spec("\u27e8\u03c6\u27e9#dA#u = Q / (A \u03c1#dg#u \u221a(gD))", "D/d",
                       "\u27e8\u03c6\u27e9#dA#u", true, false);
    per_grain(
        p, [](const analysis::Group& g) { return g.ratio(); },
        [](const analysis::Group& g) {
            return std::pair{g.phi_A, g.phi_A_se};
        });
    PlotSeries ff;
    ff.label = fmt::format("\u03c6#dff#u = {:.3f}", r_.phi_ff.value);
    ff.color = 0;
    ff.style = PlotSeries::Style::dashed;
    ff.x = {xmin_, xmax_};
    ff.y = {r_.phi_ff.value, r_.phi_ff.value};
    p.series.push_back(ff);
    figure(p, "fig3c_phi_vs_ratio");
}

// Fig. 3a: <u_z>_A / sqrt(gD) from the DEM, with 1 - (D/d)^beta (S.V, beta = -0.63).
void ReportWriter::fig3a_uz_vs_ratio() {
    auto p = plot_spec("DEM: mean velocity at the aperture", "D/d",
                       "\u27e8u#dz#u\u27e9#dA#u / \u221a(gD)", true, false);
    dem_series(
        p,
        [](const DemGroup& g) {
            return std::pair{g.uz, g.uz_se};
        },
        "");
    if (beta_fit_.ok) {
        const double beta = beta_fit_.params[0];
        auto fit =
            line_of(fmt::format("1 \u2212 (D/d)#u\u03b2#d, fitted: \u03b2 = {:.2f} \u00b1 {:.2f}",
                                beta, beta_fit_.se[0]),
                    0, PlotSeries::Style::line, [beta](double x) { return 1 - std::pow(x, beta); });
        p.series.push_back(fit);
    }
    p.series.push_back(line_of("1 \u2212 (D/d)#u\u22120.63#d (S.V)", 7, PlotSeries::Style::dashed,
                               [](double x) { return 1 - std::pow(x, -0.63); }));
    figure(p, "fig3a_uz_vs_ratio");
}

// Fig. S3: u_c and <u_z>_A over sqrt(gD), with the free-fall centre value 5/4.
void ReportWriter::figS3_uc_uz_vs_ratio() {
    auto p = plot_spec("DEM: centre and mean velocities", "D/d", "u / \u221a(gD)", true, false);
    dem_series(
        p,
        [](const DemGroup& g) {
            return std::pair{g.uc, g.uc_se};
        },
        ", u#dc#u", PlotSeries::Marker::circle);
    dem_series(
        p,
        [](const DemGroup& g) {
            return std::pair{g.uz, g.uz_se};
        },
        ", \u27e8u#dz#u\u27e9#dA#u", PlotSeries::Marker::triangle);
    p.series.push_back(line_of("u#dc#u = (5/4) \u221a(gD) (free fall)", 0,
                               PlotSeries::Style::dashed, [](double) { return 1.25; }));
    figure(p, "figS3_uc_uz_vs_ratio");
}

// Fig. S4: <phi>_A from the DEM's fields (open markers) beside the experiments' by mass
// conservation (filled), a grain in its colour. Only for a campaign with DEM groups.
void ReportWriter::figS4_phi_vs_ratio() {
    // The title says what the figure holds: a DEM-only campaign has no experiments.
    const bool experiments =
        std::any_of(r_.groups.begin(), r_.groups.end(),
                    [&](const analysis::Group& g) { return !is_dem_group(dem_, g); });
    auto p = plot_spec(experiments ? "\u27e8\u03c6\u27e9#dA#u: DEM and experiments"
                                   : "\u27e8\u03c6\u27e9#dA#u: DEM",
                       "D/d", "\u27e8\u03c6\u27e9#dA#u", true, false);
    dem_series(
        p,
        [](const DemGroup& g) {
            return std::pair{g.phi, g.phi_se};
        },
        " (DEM fields)");
    per_grain(
        p, [](const analysis::Group& g) { return g.ratio(); },
        [](const analysis::Group& g) {
            return std::pair{g.phi_A, g.phi_A_se};
        },
        [&](const analysis::Group& g) { return !is_dem_group(dem_, g); }, " (mass conservation)");
    if (average_fit_.ok) {
        const double phi_ff = average_fit_.params[0], l = average_fit_.params[1];
        auto fit =
            line_of(fmt::format("DEM fit: \u03c6#dff#u = {:.3f}, \u2113 = {:.2f} d", phi_ff, l), 7,
                    PlotSeries::Style::line,
                    [=](double x) { return phi_ff * analysis::packing_average_ratio(x / l); });
        p.series.push_back(fit);
    }
    p.series.push_back(line_of(fmt::format("\u03c6#dff#u = {:.3f}", r_.phi_ff.value), 0,
                               PlotSeries::Style::dashed, [&](double) { return r_.phi_ff.value; }));
    figure(p, "figS4_phi_vs_ratio");
}

// Figs. 4 and S7: F vs D/d with the laws (fitted solid, published dashed). Fig. 4: the
// exponential and Beverloo; Fig. S7: every law, experiments and simulations apart.
void ReportWriter::fig_F_vs_ratio(bool all_laws) {
    auto p = plot_spec("F = Q / Q#dff#u", "D/d", "F", true, false);
    // Each grain in its colour: experiments filled, simulations open.
    for (bool simulated : {false, true})
        per_grain(
            p, [](const analysis::Group& g) { return g.ratio(); },
            [](const analysis::Group& g) {
                return std::pair{g.F, g.F_se};
            },
            [&](const analysis::Group& g) { return is_dem_group(dem_, g) == simulated; },
            simulated ? " (DEM)" : "",
            simulated ? PlotSeries::Marker::circle : PlotSeries::Marker::disc);
    for (const auto& f : r_.fits) {
        if (!f.ok) continue;
        if (!all_laws && f.law != analysis::Law::exponential && f.law != analysis::Law::beverloo)
            continue;
        p.series.push_back(law_line(f.law, f.params,
                                    fmt::format("{}, fitted (RMSE {:.3f})", f.name, f.rmse),
                                    law_colour(f.law), PlotSeries::Style::line));
    }
    for (const auto& pub : r_.published) {
        if (!all_laws && pub.law != analysis::Law::exponential &&
            pub.law != analysis::Law::beverloo)
            continue;
        p.series.push_back(law_line(pub.law, pub.params,
                                    fmt::format("{}, published (RMSE {:.3f})", pub.name, pub.rmse),
                                    law_colour(pub.law), PlotSeries::Style::dashed));
    }
    figure(p, all_laws ? "figS7_F_vs_ratio" : "fig4_F_vs_ratio");
}

// The table of fitted parameters beside the published ones (Markdown and CSV).
void ReportWriter::parameter_table() {
    std::string md =
        "| law | parameter | fitted | ± se | published | RMSE of F (fitted) | RMSE of F "
        "(published) |\n"
        "|---|---|---|---|---|---|---|\n";
    std::string csv = "law,parameter,fitted,se,published,rmse_F_fitted,rmse_F_published\n";
    for (const auto& f : r_.fits) {
        const auto& info = analysis::law_info(f.law);
        const analysis::CampaignResult::Published* pub = nullptr;
        for (const auto& p : r_.published)
            if (p.law == f.law) pub = &p;
        for (std::size_t i = 0; i < info.params.size(); ++i) {
            std::string fitted =
                f.ok && i < f.params.size() ? fmt::format("{:.4g}", f.params[i]) : "-";
            std::string se = f.ok && i < f.se.size() ? fmt::format("{:.2g}", f.se[i]) : "-";
            std::string pv = pub ? fmt::format("{:g}", pub->params[i]) : "-";
            std::string rf = f.ok ? fmt::format("{:.4f}", f.rmse) : "-";
            std::string rp = pub ? fmt::format("{:.4f}", pub->rmse) : "-";
            md += fmt::format("| {} | {} | {} | {} | {} | {} | {} |\n", f.name, info.params[i],
                              fitted, se, pv, rf, rp);
            csv += fmt::format("{},{},{},{},{},{},{}\n", f.name, info.params[i],
                               fitted == "-" ? "" : fitted, se == "-" ? "" : se,
                               pv == "-" ? "" : pv, rf == "-" ? "" : rf, rp == "-" ? "" : rp);
        }
    }
    md += fmt::format("\nphi_ff = {:.4f} ± {:.4f} ({})", r_.phi_ff.value, r_.phi_ff.se,
                      r_.phi_ff.method);
    if (r_.phi_ff.large_D)
        md += fmt::format(
            "; from D/d > threshold: {:.4f} (RMSE {:.4f}, {} group{}), biased low by about "
            "{:.4f} "
            "under F = 1 - exp(-D/{:.3g}d)",
            r_.phi_ff.large_D->value, r_.phi_ff.large_D->rmse, r_.phi_ff.large_D->groups,
            r_.phi_ff.large_D->groups == 1 ? "" : "s", r_.phi_ff.large_D->bias,
            r_.phi_ff.large_D->bias_n);
    if (r_.phi_ff.joint && r_.phi_ff.joint->ok)
        md += fmt::format("; joint fit: phi_ff = {:.4f} ± {:.4f}, n = {:.3g} ± {:.2g}",
                          r_.phi_ff.joint->phi_ff, r_.phi_ff.joint->phi_ff_se, r_.phi_ff.joint->n,
                          r_.phi_ff.joint->n_se);
    md += fmt::format(
        ".\n\nSaturation against Q_ff: Beverloo (C = 0.58) at 4 C phi_b / (pi phi_ff) = "
        "{:.3f}, "
        "Benyamine (C' = 0.75) at C' phi_b / phi_ff = {:.3f}, for phi_b = {:.3f}.\n",
        r_.beverloo_saturation, r_.benyamine_saturation, r_.phi_b);
    table("parameters.md", md);
    table("parameters.csv", csv);
}

// The DEM's numbers beside the paper's (docs/paper-study.md's table): the fits to the fields,
// the velocities at the largest D/d, the covariance error at the smallest and the largest.
void ReportWriter::dem_table() {
    // A value to its error's digits (report/numbers), or to the digits `form` gives when its
    // error is 0 (a group of one trial, a fit through every point: below 1e-9 of the value) or
    // unknown.
    auto pm = [](double v, double se, const char* form) {
        if (std::isfinite(se) && se > 1e-9 * std::abs(v)) return value_with_error(v, se);
        return fmt::format(fmt::runtime(form), v) + (std::isfinite(se) ? " ± 0" : " ± ?");
    };
    auto fitted = [&](const analysis::ApertureFit& f, std::size_t i, const char* form) {
        return f.ok ? pm(f.params[i], f.se[i], form) : fmt::format("- ({})", f.message);
    };
    std::string md = "| quantity | siloflux (DEM) | the paper |\n|---|---|---|\n";
    md += fmt::format("| phi_ff of the plug, from the profiles phi(x) | {} | 0.56 |\n",
                      fitted(wall_fit_, 0, "{:.3f}"));
    md += fmt::format("| l/d from the profiles phi(x) | {} | 1.2 |\n",
                      fitted(wall_fit_, 1, "{:.2f}"));
    md += fmt::format("| phi_ff from <phi>_A | {} | 0.56 |\n", fitted(average_fit_, 0, "{:.3f}"));
    md += fmt::format("| l/d from <phi>_A | {} | 1.2 (experiments: 1) |\n",
                      fitted(average_fit_, 1, "{:.2f}"));
    md += fmt::format("| beta of <u_z>_A/sqrt(gD) = 1 - (D/d)^beta | {} | -0.63 |\n",
                      fitted(beta_fit_, 0, "{:.3f}"));
    const auto lo = std::min_element(dem_.begin(), dem_.end(),
                                     [](auto& a, auto& b) { return a.ratio < b.ratio; });
    const auto hi = std::max_element(dem_.begin(), dem_.end(),
                                     [](auto& a, auto& b) { return a.ratio < b.ratio; });
    md += fmt::format("| <u_z>_A/sqrt(gD) at the largest D/d ({:.3g}) | {} | > 0.7, -> 1 |\n",
                      hi->ratio, pm(hi->uz, hi->uz_se, "{:.3f}"));
    md += fmt::format("| u_c/sqrt(gD) at the largest D/d ({:.3g}) | {} | -> 5/4 |\n", hi->ratio,
                      std::isfinite(hi->uc) ? pm(hi->uc, hi->uc_se, "{:.3f}") : "-");
    auto pct = [](double v) {
        return std::isfinite(v) ? fmt::format("{:.3g} %", 100 * v) : std::string("-");
    };
    md += fmt::format("| covariance error at the smallest D/d ({:.3g}) | {} | about 1.5 % |\n",
                      lo->ratio, pct(lo->covariance_error));
    md += fmt::format(
        "| covariance error at the largest D/d ({:.3g}) | {} | < 0.01 % for D >= 20 d |\n",
        hi->ratio, pct(hi->covariance_error));
    for (const auto& f : r_.fits) {
        if (f.law == analysis::Law::exponential)
            md += fmt::format("| n of F = 1 - exp(-D/nd) | {} | 10-15 (13) |\n",
                              f.ok ? pm(f.params[0], f.se[0], "{:.1f}") : "- (" + f.message + ")");
        if (f.law == analysis::Law::two_parameter && f.ok)
            md +=
                fmt::format("| beta, l/d of F's two-parameter law | {}, {} | -0.63, 1.2 |\n",
                            pm(f.params[0], f.se[0], "{:.3f}"), pm(f.params[1], f.se[1], "{:.2f}"));
    }
    md += fmt::format(
        "\n{} DEM group{} ({} with profiles); uncertainties are one standard "
        "error: of the fit's parameters, or over a group's trials (0 for one "
        "trial).\n",
        dem_.size(), dem_.size() == 1 ? "" : "s",
        std::count_if(dem_.begin(), dem_.end(), [](const DemGroup& g) { return !g.r_m.empty(); }));
    table("dem_fields.md", md);
}

}  // namespace

ReportFiles write_report(db::Database& db, const pipeline::CampaignRun& run, const std::string& dir,
                         bool per_trial) {
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec) throw std::runtime_error(fmt::format("cannot create {}: {}", dir, ec.message()));
    ReportWriter w(db, run, dir);
    if (per_trial) w.trial_figures();
    if (run.result.ok && !run.result.groups.empty()) w.campaign_figures();
    return std::move(w).files();
}

}  // namespace siloflux::report
