// A campaign database made without hardware or simulation, for tests and benchmarks: trials of
// the paper's grains and apertures whose M(t) follows Q = Q_ff(phi_ff) (1 - exp(-D/(n d))),
// with a ramped onset, 0.01 g steps and noise, at 10 Hz.
#pragma once

#include <cmath>
#include <cstdint>
#include <random>
#include <string>

#include "analysis/flux_laws.hpp"
#include "db/catalog.hpp"
#include "db/trials.hpp"

namespace siloflux::test {

struct SyntheticCampaign {
    double phi_ff = 0.55, n = 13.0, noise_rel = 0.02;  // trial-to-trial scatter of Q
    double ratio_min = 4, ratio_max = 160;
    int repeats = 3;
    int samples = 600;  // per trial, at 10 Hz
    int max_trials = 1 << 30;
    std::uint64_t seed = 1;

    // Returns the number of trials written.
    int write(db::Database& d) const {
        db::load_paper_catalog(d);
        std::mt19937_64 rng(seed);
        std::normal_distribution<double> n01(0, 1);
        int written = 0;
        for (const auto& g : db::list_grains(d)) {
            for (const auto& a : db::list_apertures(d)) {
                double x = a.D_mm / g.d_mm;
                if (x < ratio_min || x > ratio_max || a.name.find("steel") != std::string::npos)
                    continue;
                double Q = analysis::free_fall_flux_kg_s(a.D_mm / 1000, *g.rho_kg_m3, phi_ff) *
                           (1 - std::exp(-x / n));
                for (int k = 0; k < repeats && written < max_trials; ++k) {
                    double q = Q * (1 + noise_rel * n01(rng));
                    db::TrialStart s;
                    s.source = db::TrialSource::simulation;
                    s.grain_id = g.id;
                    s.aperture_id = a.id;
                    double fill = std::min(5.0, q * samples / 10.0 * 1.5);
                    s.fill_kg = fill;
                    db::TrialWriter w(d, s);
                    for (int i = 0; i < samples; ++i) {
                        double t = 0.1 * i, tau = t - 1.0;
                        double m = tau <= 0    ? 0
                                   : tau < 0.3 ? q * tau * tau / 0.6
                                               : q * (tau - 0.15);
                        m = std::min(m, fill) * 1000.0 + 0.01 * n01(rng);
                        double v = std::round(m * 100) / 100;
                        w.add_sample({i, t, 1.8e9 + t, v, "g", tau <= 0, "synthetic"});
                    }
                    w.finish({db::TrialStatus::complete, "synthetic", samples, 0});
                    ++written;
                }
            }
        }
        return written;
    }
};

}  // namespace siloflux::test
