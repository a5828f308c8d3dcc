// The flux analysis on synthetic balance records of known Q.
#include <catch2/catch.hpp>

#include <cmath>
#include <random>

#include "analysis/flux_fit.hpp"

using namespace siloflux::analysis;

namespace {

// A balance record of a discharge: the true mass (ramped onset, constant Q, an optional list of
// stops), the impact force of the falling stream (Q v / g, gone while stopped), a first-order
// filter of time constant tau (the balance's own), white noise, 0.01 g steps, 10 Hz output with
// jitter, an isolated spike and a lost sample.
struct Synth {
    double Q_kg_s = 0.2, t_open = 2.0, onset = 0.3, fill_kg = 3.0, duration = 20.0;
    double noise_g = 0.02, tau_s = 0.15, drop_m = 0.3, jitter_s = 0.001;
    std::vector<std::pair<double, double>> stops;  // (start after opening, length)
    bool spike = true, lose_one = true;
    std::pair<double, double> hole{0, 0};  // a reconnect: no samples from .first for .second s
    std::uint64_t seed = 1;

    // Seconds of flow between the opening and time t (stops excluded).
    double flowing(double t) const {
        double tau = t - t_open;
        if (tau <= 0) return 0;
        double lost = 0;
        for (auto [s, len] : stops) lost += std::clamp(tau - s, 0.0, len);
        return tau - lost;
    }
    bool stopped(double t) const {
        for (auto [s, len] : stops)
            if (t - t_open > s && t - t_open < s + len) return true;
        return false;
    }
    double true_kg(double t) const {
        double f = flowing(t);
        double m = f < onset ? Q_kg_s * f * f / (2 * onset) : Q_kg_s * (f - onset / 2);
        return std::min(m, fill_kg);
    }
    void make(std::vector<double>& ts, std::vector<double>& ms) const {
        std::mt19937_64 rng(seed);
        std::normal_distribution<double> n01(0, 1);
        std::uniform_real_distribution<double> jit(-jitter_s, jitter_s);
        const double dt = 0.01, v = std::sqrt(2 * 9.81 * drop_m);
        double filt = 0;
        int k = 0;
        for (double t = 0; t < duration; t += dt, ++k) {
            double m = true_kg(t);
            bool flowing_now = t > t_open && !stopped(t) && m < fill_kg;
            double impact = flowing_now ? Q_kg_s * v / 9.81 : 0.0;
            double raw = m + impact + noise_g * 1e-3 * n01(rng);
            filt += (raw - filt) * (dt / (tau_s + dt));
            if (k % 10 != 0) continue;
            if (lose_one && k == 1230) continue;
            if (t >= hole.first && t < hole.first + hole.second) continue;
            double shown = std::round(filt * 1e5) / 1e5;  // 0.01 g = 1e-5 kg
            if (spike && k == 1500) shown += 0.005;       // a 5 g knock on the bench
            ts.push_back(t + jit(rng));
            ms.push_back(shown);
        }
    }
};

FluxResult run(const Synth& s, std::optional<double> mark = std::nullopt, WindowConfig cfg = {}) {
    std::vector<double> t, m;
    s.make(t, m);
    return analyse_flux(t, m, mark, cfg, s.fill_kg);
}

void no_nan(const FluxResult& r) {
    for (double v : {r.Q_kg_s, r.Q_se_kg_s, r.r2, r.t0_s, r.t1_s, r.m0_kg, r.m1_kg, r.t_open_s,
                     r.m_open_kg, r.discharged_kg, r.curvature})
        CHECK(std::isfinite(v));
}

}  // namespace

TEST_CASE("fit_line recovers an exact line") {
    std::vector<double> x{0, 1, 2, 3, 4}, y{1, 3, 5, 7, 9};
    auto f = fit_line(x, y, 0, 5);
    CHECK(f.slope == Approx(2.0));
    CHECK(f.intercept == Approx(1.0));
    CHECK(f.r2 == Approx(1.0));
    CHECK(fit_line(x, y, 0, 2).n == 2);  // too few: no fit
}

TEST_CASE("Q within 0.3 % on realistic records, for fluxes from 1 g/s to 1 kg/s") {
    // 0.3 % is the accuracy goal for Q >= 1 g/s.
    for (double Q : {0.001, 0.005, 0.05, 0.2, 1.0}) {
        Synth s;
        s.Q_kg_s = Q;
        s.fill_kg = 5.0;
        s.duration = Q < 0.1 ? 40.0 : 15.0;
        auto r = run(s);
        INFO("Q = " << Q << " rule " << to_string(r.rule) << " msg " << r.message);
        REQUIRE(r.ok);
        CHECK(r.classification == "steady");
        CHECK(r.Q_kg_s == Approx(Q).epsilon(0.003));
        CHECK(r.rule == (Q >= 0.2 ? WindowRule::mass : WindowRule::time));
        no_nan(r);
    }
}

TEST_CASE("the mass window spans 0.5 to 2 kg discharged") {
    Synth s;
    auto r = run(s);
    REQUIRE(r.ok);
    CHECK(r.rule == WindowRule::mass);
    // Bounds within one sample's worth of mass (20 g at 0.2 kg/s and 10 Hz) plus the impact
    // offset (Q v / g = 49 g at 0.3 m drop), which lifts the reading after the opening.
    CHECK(r.m0_kg == Approx(0.5).margin(0.075));
    CHECK(r.m1_kg == Approx(2.0).margin(0.075));
    CHECK(r.t_open_s == Approx(s.t_open).margin(0.25));
    CHECK_FALSE(r.opening_marked);
    auto marked = run(s, s.t_open);
    CHECK(marked.opening_marked);
    CHECK(marked.t_open_s == s.t_open);
}

TEST_CASE("the standard error covers the truth at its stated level over many seeds") {
    // 400 records whose noise the balance's filter correlates (rho = 0.5 between samples). The
    // stated 95 % interval (Student's t on the effective degrees of freedom) should cover the
    // true Q in about 95 % of them. Measured when this test was written: 0.92. The bounds
    // 0.89-0.99 allow the binomial spread for n = 400 (+-1.1 %) and the known shortfall of an
    // AR(1) error model when white noise (timestamp jitter, 0.01 g steps) is mixed in.
    int covered = 0, n = 400;
    double se_sum = 0, err2 = 0;
    for (int i = 0; i < n; ++i) {
        Synth s;
        s.seed = static_cast<std::uint64_t>(1000 + i);
        s.noise_g = 2.0;  // enough noise that the interval is not dominated by the 0.01 g steps
        s.spike = false;
        auto r = run(s);
        REQUIRE(r.ok);
        double e = r.Q_kg_s - s.Q_kg_s;
        covered += std::abs(e) <= r.Q_ci95_kg_s;
        se_sum += r.Q_se_kg_s;
        err2 += e * e;
    }
    double frac = static_cast<double>(covered) / n;
    double ratio = std::sqrt(err2 / n) / (se_sum / n);
    INFO("coverage " << frac << ", rms error / mean se " << ratio);
    CHECK(frac >= 0.89);
    CHECK(frac <= 0.99);
    CHECK(ratio == Approx(1.0).margin(0.15));
}

TEST_CASE("strongly filtered noise (pure AR(1), rho = 0.82): the interval still covers") {
    // Without timestamp jitter a sampled first-order filter makes exactly AR(1) residuals.
    // With tau = 0.5 s the window holds only about 15 effective samples, so rho and the error
    // are themselves uncertain; the t interval accounts for that. Measured over four sets of
    // 400 seeds when this test was written: 0.925-0.932 for a stated 0.95.
    int covered = 0, n = 400;
    for (int i = 0; i < n; ++i) {
        Synth s;
        s.seed = static_cast<std::uint64_t>(5000 + i);
        s.noise_g = 5.0;
        s.tau_s = 0.5;
        s.jitter_s = 0.0;
        s.spike = false;
        auto r = run(s);
        REQUIRE(r.ok);
        covered += std::abs(r.Q_kg_s - s.Q_kg_s) <= r.Q_ci95_kg_s;
    }
    double frac = static_cast<double>(covered) / n;
    INFO("coverage " << frac);
    CHECK(frac >= 0.90);
    CHECK(frac <= 0.99);
}

TEST_CASE("no flow is classified as such, without NaN") {
    Synth s;
    s.Q_kg_s = 0.0;
    auto r = run(s);
    CHECK(r.ok);
    CHECK(r.classification == "no_flow");
    no_nan(r);
}

TEST_CASE("a trial with two clogs is intermittent, each clog with its time and duration") {
    Synth s;
    s.Q_kg_s = 0.1;
    s.duration = 30.0;
    s.fill_kg = 5.0;
    s.stops = {{4.0, 3.0}, {12.0, 2.0}};
    auto r = run(s);
    REQUIRE(r.ok);
    CHECK(r.classification == "intermittent");
    REQUIRE(r.clogs.size() == 2);
    // Times within 0.5 s: the filter lag (0.15 s) and the 0.1 s sampling blur the edges.
    CHECK(r.clogs[0].t_s == Approx(s.t_open + 4.0).margin(0.5));
    CHECK(r.clogs[0].duration_s == Approx(3.0).margin(0.5));
    CHECK(r.clogs[1].t_s == Approx(s.t_open + 12.0).margin(0.5));
    CHECK(r.clogs[1].duration_s == Approx(2.0).margin(0.5));
    no_nan(r);
}

TEST_CASE("a reconnect gap in the record is neither a clog nor a bias") {
    Synth s;
    s.Q_kg_s = 0.1;
    s.fill_kg = 5.0;
    s.duration = 30.0;
    s.hole = {12.0, 4.0};  // 4 s without samples inside the mass window (7 to 22 s)
    auto r = run(s);
    REQUIRE(r.ok);
    CHECK(r.clogs.empty());
    CHECK(r.classification == "steady");
    CHECK(r.rule == WindowRule::mass);
    CHECK(r.Q_kg_s == Approx(0.1).epsilon(0.003));
}

TEST_CASE("a flow that stops for good before the silo is empty is clogged") {
    Synth s;
    s.Q_kg_s = 0.1;
    s.duration = 20.0;
    s.fill_kg = 5.0;
    s.stops = {{6.0, 100.0}};
    auto r = run(s);
    REQUIRE(r.ok);
    CHECK(r.classification == "clogged");
    REQUIRE(r.t_end_s);
    CHECK(*r.t_end_s == Approx(s.t_open + 6.0).margin(0.5));
    CHECK(r.rule == WindowRule::steady_stretch);
    CHECK(r.Q_kg_s == Approx(0.1).epsilon(0.01));
}

TEST_CASE("a small fill that ends early falls back to the steady stretch and says so") {
    Synth s;
    s.Q_kg_s = 0.05;
    s.fill_kg = 0.6;  // 12 s of flow: neither 2 kg nor 31 s
    s.duration = 25.0;
    auto r = run(s);
    REQUIRE(r.ok);
    CHECK(r.rule == WindowRule::steady_stretch);
    CHECK_FALSE(r.message.empty());
    CHECK(r.classification == "steady");
    CHECK(r.Q_kg_s == Approx(0.05).epsilon(0.005));
}

TEST_CASE("bad records and window settings give a reason, not a number") {
    std::vector<double> t{0, 1, 2}, m{0, 0, 0};
    auto r = analyse_flux(t, m, std::nullopt);
    CHECK_FALSE(r.ok);
    CHECK_THAT(r.message, Catch::Contains("too few"));
    std::vector<double> t2(20), m2(20, 0.0);
    for (int i = 0; i < 20; ++i) t2[static_cast<std::size_t>(i)] = i % 5;
    CHECK_THAT(analyse_flux(t2, m2, std::nullopt).message, Catch::Contains("go backwards"));
    std::vector<double> t3(20, 4.0);
    CHECK_THAT(analyse_flux(t3, m2, std::nullopt).message, Catch::Contains("same time"));
    WindowConfig bad;
    bad.m_lo_kg = 2.0;
    bad.m_hi_kg = 0.5;
    CHECK_THROWS_AS(bad.validate(), std::invalid_argument);
}

TEST_CASE("lines that share a read's time stamp are fitted like any others") {
    // A host stalled for 0.2 s delivers two or three lines in one read, all stamped with that
    // read's time. Q must come out as without the stall (within 0.5 %: the stamps move by up
    // to 0.2 s for 3 of 200 samples).
    std::vector<double> t, m;
    for (int i = 0; i < 300; ++i) {
        double ti = 0.1 * i;
        t.push_back(ti);
        m.push_back(ti < 2.0 ? 0.0 : 0.25 * (ti - 2.0));
    }
    for (int k : {80, 150, 220})
        t[static_cast<std::size_t>(k)] = t[static_cast<std::size_t>(k) + 1] =
            t[static_cast<std::size_t>(k) + 2];
    auto r = analyse_flux(t, m, std::nullopt);
    REQUIRE(r.ok);
    CHECK(r.Q_kg_s == Approx(0.25).epsilon(0.005));
}
