#include "report/report.hpp"
#include "report/numbers.hpp"

#include <fmt/format.h>
#include <plplot.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>

namespace siloflux::report {

namespace fs = std::filesystem;

namespace {

// Palette for colour map 0: white background (PLplot's default is black), black axes.
struct Rgb {
    int r, g, b;
};
const Rgb palette[] = {{255, 255, 255}, {0, 0, 0},      {31, 119, 180},  {214, 39, 40},
                       {44, 160, 44},   {255, 127, 14}, {148, 103, 189}, {140, 86, 75},
                       {127, 127, 127}, {23, 190, 207}, {188, 189, 34},  {227, 119, 194}};
constexpr int palette_size = sizeof palette / sizeof palette[0];

void draw(const PlotSpec& s, const char* device, const std::string& file) {
    plsdev(device);
    plsfnam(file.c_str());
    plspage(0, 0, 1200, 640, 0, 0);
    for (int i = 0; i < palette_size; ++i) plscol0(i, palette[i].r, palette[i].g, palette[i].b);
    plscolbg(255, 255, 255);
    plinit();
    auto tx = [&](double v) { return s.log_x ? std::log10(v) : v; };
    auto ty = [&](double v) { return s.log_y ? std::log10(v) : v; };
    double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
    for (const auto& ser : s.series)
        for (std::size_t i = 0; i < ser.x.size(); ++i) {
            double x = ser.x[i], y = ser.y[i];
            if (!std::isfinite(x) || !std::isfinite(y) || (s.log_x && x <= 0) ||
                (s.log_y && y <= 0))
                continue;
            x0 = std::min(x0, tx(x)), x1 = std::max(x1, tx(x));
            y0 = std::min(y0, ty(y)), y1 = std::max(y1, ty(y));
        }
    if (!(x1 > x0)) x0 -= 1, x1 += 1;
    if (!(y1 > y0)) y0 -= 1, y1 += 1;
    double px = 0.04 * (x1 - x0), py = 0.06 * (y1 - y0);
    plcol0(1);
    plschr(0, 1.1);
    // The plot on the left 60 %, the legend outside it on the right: it never hides data.
    pladv(0);
    plvpor(0.12, 0.58, 0.14, 0.9);
    plwind(x0 - px, x1 + px, y0 - py, y1 + py);
    plbox(s.log_x ? "bcnstl" : "bcnst", 0, 0, s.log_y ? "bcnstvl" : "bcnstv", 0, 0);
    pllab(s.xlabel.c_str(), s.ylabel.c_str(), s.title.c_str());
    std::vector<PLINT> opts, lcol, lsty, scol, snum;
    std::vector<PLFLT> lwid, sscale;
    std::vector<const char*> text, syms;
    for (const auto& ser : s.series) {
        std::vector<PLFLT> x, y, lo, hi, ex;
        for (std::size_t i = 0; i < ser.x.size(); ++i) {
            double a = ser.x[i], b = ser.y[i];
            if (!std::isfinite(a) || !std::isfinite(b) || (s.log_x && a <= 0) ||
                (s.log_y && b <= 0))
                continue;
            x.push_back(tx(a));
            y.push_back(ty(b));
            if (!ser.y_lo.empty()) {
                ex.push_back(tx(a));
                lo.push_back(ty(std::max(ser.y_lo[i], s.log_y ? 1e-300 : -1e300)));
                hi.push_back(ty(ser.y_hi[i]));
            }
        }
        int color = 1 + (ser.color % (palette_size - 1));
        plcol0(color);
        if (ser.style == PlotSeries::Style::points) {
            plwidth(1.0);
            pllsty(1);
            if (!x.empty()) plstring(static_cast<PLINT>(x.size()), x.data(), y.data(), "#(728)");
            if (!ex.empty()) plerry(static_cast<PLINT>(ex.size()), ex.data(), lo.data(), hi.data());
        } else {
            pllsty(ser.style == PlotSeries::Style::dashed ? 2 : 1);
            plwidth(2.0);
            if (x.size() >= 2) plline(static_cast<PLINT>(x.size()), x.data(), y.data());
            pllsty(1);
        }
        if (!ser.label.empty()) {
            opts.push_back(ser.style == PlotSeries::Style::points ? PL_LEGEND_SYMBOL
                                                                  : PL_LEGEND_LINE);
            lcol.push_back(color);
            lsty.push_back(ser.style == PlotSeries::Style::dashed ? 2 : 1);
            lwid.push_back(2.0);
            scol.push_back(color);
            sscale.push_back(1.0);
            snum.push_back(3);
            text.push_back(ser.label.c_str());
            syms.push_back("#(728)");
        }
    }
    if (!text.empty()) {
        PLFLT w = 0, h = 0;
        std::vector<PLINT> tcol(text.size(), 1);
        plwidth(1.0);
        pllegend(&w, &h, PL_LEGEND_BACKGROUND | PL_LEGEND_BOUNDING_BOX,
                 PL_POSITION_RIGHT | PL_POSITION_OUTSIDE, 0.015, 0.0, 0.04, 0, 1, 1, 0, 0,
                 static_cast<PLINT>(text.size()), opts.data(), 0.6, 0.6, 1.8, 0.0, tcol.data(),
                 text.data(), nullptr, nullptr, nullptr, nullptr, lcol.data(), lsty.data(),
                 lwid.data(), scol.data(), sscale.data(), snum.data(), syms.data());
    }
    plend1();
}

std::vector<double> logspace(double a, double b, int n) {
    std::vector<double> v;
    for (int i = 0; i < n; ++i) v.push_back(a * std::pow(b / a, static_cast<double>(i) / (n - 1)));
    return v;
}

}  // namespace

void write_plot(const PlotSpec& spec, const std::string& base) {
    for (auto [dev, ext] : {std::pair{"pngcairo", ".png"}, std::pair{"svgcairo", ".svg"}}) {
        std::string file = base + ext;
        draw(spec, dev, file);
        std::error_code ec;
        if (!fs::exists(file, ec) || fs::file_size(file, ec) == 0)
            throw std::runtime_error(fmt::format("PLplot did not write {}", file));
    }
}

ReportFiles write_report(db::Database& db, const pipeline::CampaignRun& run, const std::string& dir,
                         bool per_trial) {
    ReportFiles out;
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec) throw std::runtime_error(fmt::format("cannot create {}: {}", dir, ec.message()));
    auto add = [&](const std::string& base, bool figure) {
        if (figure) {
            out.written.push_back(base + ".png");
            out.written.push_back(base + ".svg");
        } else {
            out.written.push_back(base);
        }
    };
    const auto& r = run.result;

    // Per trial: M(t) with the window and the fit (the paper's Fig. 2 inset).
    if (per_trial) {
        for (const auto& a : run.trials) {
            if (!a.flux.ok) continue;
            auto s = db::load_samples(db, a.trial.id);
            PlotSeries all, win, fit;
            all.label = "M(t)";
            all.color = 7;
            win.label = fmt::format("{} window", analysis::to_string(a.flux.rule));
            win.color = 1;
            win.style = PlotSeries::Style::points;
            fit.label =
                fmt::format("Q = {} kg/s", value_with_error(a.flux.Q_kg_s, a.flux.Q_se_kg_s));
            fit.color = 2;
            // The window's flowing segments, each with the analysis's line: a stop in the
            // window is a gap, without window points or line.
            const auto& segs = a.flux.segments;
            for (std::size_t i = 0; i < s.t_s.size(); ++i) {
                double kg = pipeline::sample_grams(s.value[i], s.unit(i), a.trial.id,
                                                   static_cast<std::int64_t>(i)) /
                            1000.0;
                all.x.push_back(s.t_s[i]);
                all.y.push_back(kg);
                if (std::any_of(segs.begin(), segs.end(), [&](const auto& g) {
                        return s.t_s[i] >= g.t0_s && s.t_s[i] <= g.t1_s;
                    })) {
                    win.x.push_back(s.t_s[i]);
                    win.y.push_back(kg);
                }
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
            PlotSpec p{fmt::format("trial {} ({}, {})", a.trial.id,
                                   a.trial.grain.empty() ? "-" : a.trial.grain,
                                   a.trial.aperture.empty() ? "-" : a.trial.aperture),
                       "t (s)",
                       "M (kg)",
                       false,
                       false,
                       series};
            auto base = (fs::path(dir) / fmt::format("trial-{}", a.trial.id)).string();
            write_plot(p, base);
            add(base, true);
        }
    }
    if (!r.ok || r.groups.empty()) return out;

    // Fig. 2: Q vs D for every grain, with Q_ff.
    std::vector<std::string> grains;
    for (const auto& g : r.groups)
        if (std::find(grains.begin(), grains.end(), g.grain) == grains.end())
            grains.push_back(g.grain);
    // One point series per grain batch: x(group), and (value, standard error) for the error bars.
    auto per_grain = [&](PlotSpec& p, auto x_of, auto y_of) {
        for (std::size_t k = 0; k < grains.size(); ++k) {
            PlotSeries s;
            s.label = grains[k];
            s.color = static_cast<int>(k) + 1;
            s.style = PlotSeries::Style::points;
            for (const auto& g : r.groups) {
                if (g.grain != grains[k]) continue;
                auto [y, se] = y_of(g);
                s.x.push_back(x_of(g));
                s.y.push_back(y);
                s.y_lo.push_back(y - se);
                s.y_hi.push_back(y + se);
            }
            p.series.push_back(s);
        }
    };
    {
        PlotSpec p{"Mass flux", "D (mm)", "Q (kg/s)", true, true, {}};
        double Dmin = 1e9, Dmax = 0, rho = 0;
        per_grain(
            p, [](const analysis::Group& g) { return g.D_m * 1000; },
            [](const analysis::Group& g) {
                return std::pair{g.Q_mean, g.Q_se};
            });
        for (const auto& g : r.groups) {
            Dmin = std::min(Dmin, g.D_m);
            Dmax = std::max(Dmax, g.D_m);
            rho += g.rho_kg_m3;
        }
        rho /= static_cast<double>(r.groups.size());
        PlotSeries ff;
        ff.label = fmt::format("Q_ff, phi_ff = {:.3f}", r.phi_ff.value);
        ff.color = 0;
        for (double D : logspace(Dmin, Dmax, 50)) {
            ff.x.push_back(D * 1000);
            ff.y.push_back(analysis::free_fall_flux_kg_s(D, rho, r.phi_ff.value));
        }
        p.series.push_back(ff);
        auto base = (fs::path(dir) / "flux_vs_D").string();
        write_plot(p, base);
        add(base, true);
    }
    double xmin = 1e9, xmax = 0;
    for (const auto& g : r.groups)
        xmin = std::min(xmin, g.ratio()), xmax = std::max(xmax, g.ratio());
    // Fig. 3c: <phi>_A vs D/d, with phi_ff.
    {
        PlotSpec p{
            "Aperture packing <phi>_A = Q / (A rho_g sqrt(gD))", "D/d", "<phi>_A", true, false, {}};
        per_grain(
            p, [](const analysis::Group& g) { return g.ratio(); },
            [](const analysis::Group& g) {
                return std::pair{g.phi_A, g.phi_A_se};
            });
        PlotSeries ff;
        ff.label = fmt::format("phi_ff = {:.3f} ({})", r.phi_ff.value, r.phi_ff.method);
        ff.color = 0;
        ff.style = PlotSeries::Style::dashed;
        ff.x = {xmin, xmax};
        ff.y = {r.phi_ff.value, r.phi_ff.value};
        p.series.push_back(ff);
        auto base = (fs::path(dir) / "phi_vs_ratio").string();
        write_plot(p, base);
        add(base, true);
    }
    // Figs. 4 and S7: F vs D/d with the fitted laws, and the published ones dashed.
    {
        PlotSpec p{"F = Q / Q_ff", "D/d", "F", true, false, {}};
        PlotSeries pts;
        pts.label = "trials (group means)";
        pts.color = 1;
        pts.style = PlotSeries::Style::points;
        for (const auto& g : r.groups) {
            pts.x.push_back(g.ratio());
            pts.y.push_back(g.F);
            pts.y_lo.push_back(g.F - g.F_se);
            pts.y_hi.push_back(g.F + g.F_se);
        }
        p.series.push_back(pts);
        auto xs = logspace(std::max(1.05, xmin * 0.9), xmax * 1.1, 120);
        analysis::FluxPoint ref{0, 1e-3, r.groups.front().rho_kg_m3, r.phi_b, 0, 0};
        int color = 2;
        for (const auto& f : r.fits) {
            if (!f.ok) continue;
            PlotSeries s;
            s.color = color++;
            std::string ps;
            const auto& info = analysis::law_info(f.law);
            for (std::size_t i = 0; i < f.params.size(); ++i)
                ps += fmt::format("{}{}={:.3g}", i ? ", " : "", info.params[i], f.params[i]);
            s.label = fmt::format("{} ({}), RMSE {:.3f}", f.name, ps, f.rmse);
            for (double x : xs) {
                ref.D_m = x * ref.d_m;
                s.x.push_back(x);
                s.y.push_back(analysis::law_F(f.law, f.params, ref, r.phi_ff.value));
            }
            p.series.push_back(s);
        }
        int pub_color = 7;
        for (const auto& pub : r.published) {
            PlotSeries s;
            s.color = pub.law == analysis::Law::exponential ? 0 : pub_color++;
            s.style = PlotSeries::Style::dashed;
            s.label = fmt::format("{} (published), RMSE {:.3f}", pub.name, pub.rmse);
            for (double x : xs) {
                ref.D_m = x * ref.d_m;
                s.x.push_back(x);
                s.y.push_back(analysis::law_F(pub.law, pub.params, ref, r.phi_ff.value));
            }
            p.series.push_back(s);
        }
        auto base = (fs::path(dir) / "F_vs_ratio").string();
        write_plot(p, base);
        add(base, true);
    }
    // The table of fitted parameters beside the published ones (Markdown and CSV).
    {
        std::string md =
            "| law | parameter | fitted | ± se | published | RMSE of F (fitted) | RMSE of F "
            "(published) |\n"
            "|---|---|---|---|---|---|---|\n";
        std::string csv = "law,parameter,fitted,se,published,rmse_F_fitted,rmse_F_published\n";
        for (const auto& f : r.fits) {
            const auto& info = analysis::law_info(f.law);
            const analysis::CampaignResult::Published* pub = nullptr;
            for (const auto& p : r.published)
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
        md += fmt::format("\nphi_ff = {:.4f} ± {:.4f} ({})", r.phi_ff.value, r.phi_ff.se,
                          r.phi_ff.method);
        if (r.phi_ff.large_D)
            md += fmt::format(
                "; from D/d > threshold: {:.4f} (RMSE {:.4f}, {} groups), biased low by about "
                "{:.4f} "
                "under F = 1 - exp(-D/{:.3g}d)",
                r.phi_ff.large_D->value, r.phi_ff.large_D->rmse, r.phi_ff.large_D->groups,
                r.phi_ff.large_D->bias, r.phi_ff.large_D->bias_n);
        if (r.phi_ff.joint && r.phi_ff.joint->ok)
            md += fmt::format("; joint fit: phi_ff = {:.4f} ± {:.4f}, n = {:.3g} ± {:.2g}",
                              r.phi_ff.joint->phi_ff, r.phi_ff.joint->phi_ff_se, r.phi_ff.joint->n,
                              r.phi_ff.joint->n_se);
        md += fmt::format(
            ".\n\nSaturation against Q_ff: Beverloo (C = 0.58) at 4 C phi_b / (pi phi_ff) = "
            "{:.3f}, "
            "Benyamine (C' = 0.75) at C' phi_b / phi_ff = {:.3f}, for phi_b = {:.3f}.\n",
            r.beverloo_saturation, r.benyamine_saturation, r.phi_b);
        for (auto [name, text] :
             {std::pair{"parameters.md", &md}, std::pair{"parameters.csv", &csv}}) {
            auto path = (fs::path(dir) / name).string();
            std::ofstream f(path);
            f << *text;
            if (!f) throw std::runtime_error(fmt::format("cannot write {}", path));
            add(path, false);
        }
    }
    return out;
}

}  // namespace siloflux::report
