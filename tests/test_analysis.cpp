// The flux analysis on synthetic balance records of known Q.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "analysis/ar1_moments.hpp"
#include "analysis/flux_fit.hpp"
#include "analysis/live.hpp"
#include "analysis/sample_clock.hpp"
#include "analysis/tare.hpp"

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
        // At 1 kg/s the 5 kg fill runs out at 7 s: the flow ends before the record does.
        CHECK(r.classification == (Q >= 1.0 ? FlowClass::drained : FlowClass::steady));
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
    // true Q in about 95 % of them. Measured when this test was written: 0.945 (0.92 before
    // the second-order rho and the Satterthwaite degrees of freedom). The bounds 0.92-0.99
    // allow the binomial spread for n = 400 (+-1.1 %) and the known shortfall of an AR(1)
    // error model when white noise (timestamp jitter, 0.01 g steps) is mixed in.
    int covered = 0, n = 400;
    double se_sum = 0, err2 = 0;
    for (int i = 0; i < n; ++i) {
        Synth s;
        s.seed = 1000 + static_cast<std::uint64_t>(i);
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
    CHECK(frac >= 0.92);
    CHECK(frac <= 0.99);
    CHECK(ratio == Approx(1.0).margin(0.15));
}

TEST_CASE("the 95 % interval covers at least 94 % at every number of degrees of freedom") {
    // Pure AR(1) residuals about a line (t every 0.1 s, unit variance), short and strongly
    // correlated windows chosen for their effective degrees of freedom (the mean nu reported):
    //   N = 20,  rho = 0.9: nu ~ 1.3    N = 30,  rho = 0.7: nu ~ 2.0
    //   N = 60,  rho = 0.6: nu ~ 5.6    N = 100, rho = 0.0: nu ~ 33
    // 2000 seeded records each: the Monte Carlo error of a coverage near 95 % is 0.49 points.
    // Measured when written: 0.9455, 0.9555, 0.966, 0.9465 (the earlier t quantile clamped at
    // nu = 3 and nu = N(1 - rho)/(1 + rho) - 2 gave 0.89, 0.93, 0.94, 0.94). Below about 20
    // samples at rho = 0.9 it falls to 93 % (N = 12 to 15), with nu ~ 1.4: such results carry
    // the few_dof flag. The upper bound 0.985 keeps the interval from being merely wide.
    struct Case {
        std::size_t N;
        double rho, nu_lo, nu_hi;
    };
    for (const Case c : {Case{20, 0.9, 1.0, 1.8}, Case{30, 0.7, 1.6, 2.6}, Case{60, 0.6, 4.5, 7.0},
                         Case{100, 0.0, 25.0, 40.0}}) {
        const int reps = 2000;
        int covered = 0, flagged = 0;
        double nu_sum = 0;
        for (int k = 0; k < reps; ++k) {
            std::mt19937_64 rng(static_cast<std::uint64_t>(1000 + k));
            std::normal_distribution<double> n01(0, 1);
            std::vector<double> t(c.N), m(c.N);
            double e = n01(rng);
            for (std::size_t i = 0; i < c.N; ++i) {
                if (i) e = c.rho * e + std::sqrt(1 - c.rho * c.rho) * n01(rng);
                t[i] = 0.1 * static_cast<double>(i);
                m[i] = 0.2 * t[i] + 1e-3 * e;
            }
            auto s = slope_interval(t, m);
            covered += std::abs(s.fit.slope - 0.2) <= s.ci95;
            nu_sum += s.dof;
            flagged += s.dof < 3 ? 1 : 0;
        }
        const double frac = static_cast<double>(covered) / reps, nu = nu_sum / reps;
        INFO("N = " << c.N << ", rho = " << c.rho << ": coverage " << frac << ", mean nu " << nu
                    << ", " << flagged << " with nu < 3");
        CHECK(frac >= 0.94);
        CHECK(frac <= 0.985);
        CHECK(nu >= c.nu_lo);
        CHECK(nu <= c.nu_hi);
    }
}

TEST_CASE("the residual moments in O(N) equal the dense matrix traces") {
    // E, var and cov of e'e and e'Ae for AR(1) noise after a line fit, against S = MRM built
    // as dense matrices (irregular times, rho of both signs): to rounding.
    for (std::size_t N : {3u, 5u, 17u, 40u})
        for (double rho : {0.0, 0.3, -0.4, 0.9}) {
            std::vector<double> t(N), q1(N, 1.0 / std::sqrt(static_cast<double>(N))), q2(N);
            std::mt19937 rng(static_cast<unsigned>(N));
            std::uniform_real_distribution<double> jitter(-0.02, 0.02);
            double mt = 0;
            for (std::size_t i = 0; i < N; ++i)
                mt += t[i] = 0.1 * static_cast<double>(i) + jitter(rng);
            mt /= static_cast<double>(N);
            double sxx = 0;
            for (double x : t) sxx += (x - mt) * (x - mt);
            for (std::size_t i = 0; i < N; ++i) q2[i] = (t[i] - mt) / std::sqrt(sxx);
            using Mat = std::vector<std::vector<double>>;
            Mat R(N, std::vector<double>(N)), M = R, A(N, std::vector<double>(N, 0.0));
            for (std::size_t i = 0; i < N; ++i)
                for (std::size_t j = 0; j < N; ++j) {
                    R[i][j] =
                        std::pow(rho, std::abs(static_cast<double>(i) - static_cast<double>(j)));
                    M[i][j] = (i == j ? 1.0 : 0.0) - q1[i] * q1[j] - q2[i] * q2[j];
                    if (i + 1 == j || j + 1 == i) A[i][j] = 0.5;
                }
            auto mul = [&](const Mat& X, const Mat& Y) {
                Mat Z(N, std::vector<double>(N, 0.0));
                for (std::size_t i = 0; i < N; ++i)
                    for (std::size_t k = 0; k < N; ++k)
                        for (std::size_t j = 0; j < N; ++j) Z[i][j] += X[i][k] * Y[k][j];
                return Z;
            };
            auto tr = [&](const Mat& X) {
                double s = 0;
                for (std::size_t i = 0; i < N; ++i) s += X[i][i];
                return s;
            };
            const Mat S = mul(mul(M, R), M), AS = mul(A, S);
            const auto m = quadratic_form_moments(q1, q2, rho);
            INFO("N = " << N << ", rho = " << rho);
            CHECK(m.EY == Approx(tr(S)).margin(1e-10));
            CHECK(m.EX == Approx(tr(AS)).margin(1e-10));
            CHECK(m.VY == Approx(2 * tr(mul(S, S))).margin(1e-10));
            CHECK(m.VX == Approx(2 * tr(mul(AS, AS))).margin(1e-10));
            CHECK(m.CXY == Approx(2 * tr(mul(AS, S))).margin(1e-10));
        }
}

TEST_CASE("strongly filtered noise (pure AR(1), rho = 0.82): the interval still covers") {
    // Without timestamp jitter a sampled first-order filter makes exactly AR(1) residuals.
    // With tau = 0.5 s the window holds only about 15 effective samples, so rho and the error
    // are themselves uncertain; the t interval accounts for that. Measured when this test was
    // written: 0.965 (0.925-0.932 over four sets of 400 seeds before the second-order rho
    // and the Satterthwaite degrees of freedom).
    int covered = 0, n = 400;
    for (int i = 0; i < n; ++i) {
        Synth s;
        s.seed = 5000 + static_cast<std::uint64_t>(i);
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
    CHECK(frac >= 0.92);
    CHECK(frac <= 0.99);
}

TEST_CASE("no flow is classified as such, without NaN") {
    Synth s;
    s.Q_kg_s = 0.0;
    auto r = run(s);
    CHECK(r.ok);
    CHECK(r.classification == FlowClass::no_flow);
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
    CHECK(r.classification == FlowClass::intermittent);
    REQUIRE(r.clogs.size() == 2);
    // Times within 0.5 s: the filter lag (0.15 s) and the 0.1 s sampling blur the edges.
    CHECK(r.clogs[0].t_s == Approx(s.t_open + 4.0).margin(0.5));
    CHECK(r.clogs[0].duration_s == Approx(3.0).margin(0.5));
    CHECK(r.clogs[1].t_s == Approx(s.t_open + 12.0).margin(0.5));
    CHECK(r.clogs[1].duration_s == Approx(2.0).margin(0.5));
    no_nan(r);
}

TEST_CASE(
    "a clog inside the mass window: Q of the flowing parts, the stop left out, the bounds kept") {
    // 150 g/s stopping for 2.5 s when 1 kg has left (inside the 0.5-2 kg window). Fitting
    // the whole window gave 0.1188 kg/s (21 % low), curvature 1.28 and a window from 0.559 to
    // 2.152 kg, past its bounds.
    Synth s;
    s.Q_kg_s = 0.15;
    s.fill_kg = 5.0;
    s.duration = 30.0;
    s.stops = {{1.0 / 0.15 + 0.15, 2.5}};  // 1 kg out (the onset's 0.15 s of lag included)
    auto r = run(s);
    REQUIRE(r.ok);
    INFO(r.message);
    CHECK(r.classification == FlowClass::intermittent);
    CHECK(r.rule == WindowRule::mass);
    CHECK(r.stops_in_window == 1);
    REQUIRE(r.window_gaps.size() == 1);
    // Within 1 %: the flowing parts follow the true Q; the window's ends are the first samples
    // past its bounds (0.15 kg/s at 10 Hz: 15 g a sample, so within 0.02 kg of them).
    CHECK(r.Q_kg_s == Approx(0.15).epsilon(0.01));
    CHECK(r.m0_kg >= 0.5 - 0.02);
    CHECK(r.m0_kg <= 0.5 + 0.02);
    CHECK(r.m1_kg <= 2.0);
    CHECK(r.m1_kg >= 2.0 - 0.02);
    // The mean over the window with the stop: 1.5 kg over 10 s of flow and 2.5 s stopped.
    CHECK(r.Q_with_stops_kg_s == Approx(1.5 / (10.0 + 2.5)).epsilon(0.03));
    CHECK(std::abs(r.curvature) < curvature_flag);
    CHECK(std::find(r.flags.begin(), r.flags.end(), "curved_window") == r.flags.end());
    CHECK(r.dof > 3);
    no_nan(r);
    // Without the stop, the same record's window has no gap and a plain line.
    s.stops.clear();
    auto plain = run(s);
    CHECK(plain.classification == FlowClass::steady);
    CHECK(plain.window_gaps.empty());
    CHECK(plain.Q_kg_s == Approx(0.15).epsilon(0.005));
}

TEST_CASE("a window that is not a line is flagged") {
    // The flux halves half-way through the window (a silo that runs nearly empty): the slope
    // changes by far more than 10 % across it.
    // 0.2 kg/s until 1 kg has left, 0.1 kg/s after: the slope halves inside the 0.5-2 kg window.
    std::vector<double> t, m;
    std::mt19937_64 rng(5);
    std::normal_distribution<double> n01(0, 1);
    for (int i = 0; i < 400; ++i) {
        const double ti = 0.1 * i;
        t.push_back(ti);
        const double tau = ti - 2.0;
        m.push_back((tau <= 0  ? 0.0
                     : tau < 5 ? 0.2 * tau
                               : 1.0 + 0.1 * (tau - 5)) +
                    1e-4 * n01(rng));
    }
    auto r = analyse_flux(t, m, std::nullopt);
    REQUIRE(r.ok);
    CHECK(std::abs(r.curvature) > curvature_flag);
    CHECK(std::find(r.flags.begin(), r.flags.end(), "curved_window") != r.flags.end());
    CHECK_THAT(r.message, Catch::Contains("curved_window"));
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
    CHECK(r.classification == FlowClass::steady);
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
    CHECK(r.classification == FlowClass::clogged);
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
    CHECK(r.classification == FlowClass::drained);  // all of the known fill left
    CHECK(r.window_closed_before_end);
    CHECK(r.Q_kg_s == Approx(0.05).epsilon(0.005));
}

TEST_CASE("a flow that ends: clogged, drained or ended, with and without a known fill") {
    auto classify = [](std::optional<double> fill, double stop_after_s,
                       std::optional<double> supply_end = std::nullopt) {
        Synth s;
        s.Q_kg_s = 0.1;
        s.fill_kg = 3.0;  // the grains actually there: 30 s of flow
        s.duration = 45.0;
        if (stop_after_s > 0) s.stops = {{stop_after_s, 1000.0}};
        std::vector<double> t, m;
        s.make(t, m);
        return analyse_flux(t, m, std::nullopt, {}, fill, supply_end);
    };
    SECTION("an arch after 8 s (0.8 kg of 3 kg)") {
        auto known = classify(3.0, 8.0);
        CHECK(known.classification == FlowClass::clogged);
        CHECK(known.flow_ended);
        auto unknown = classify(std::nullopt, 8.0);
        CHECK(unknown.classification ==
              FlowClass::ended);  // the record cannot tell a clog from a drain
        CHECK(unknown.flow_ended);
        CHECK(unknown.window_closed_before_end);
    }
    SECTION("the silo emptied (all 3 kg)") {
        auto known = classify(3.0, 0);
        CHECK(known.classification == FlowClass::drained);
        auto unknown = classify(std::nullopt, 0);
        CHECK(unknown.classification == FlowClass::ended);
        // A fill given larger than what was there: the same record is a clog at 3 of 5 kg.
        CHECK(classify(5.0, 0).classification == FlowClass::clogged);
    }
    SECTION("a simulated supply that ended: the flow's end is the record's, not a clog") {
        // The DEM stopped after its discharge time; the flow ends there (about 32 s after the
        // record's start: 2 s before the opening, 30 s of flow).
        auto r = classify(5.0, 0, 32.0);
        CHECK_FALSE(r.flow_ended);
        CHECK(r.classification == FlowClass::steady);
        // An arch well before the supply's end is still one.
        CHECK(classify(5.0, 8.0, 32.0).classification == FlowClass::clogged);
    }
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

TEST_CASE("the live line's running flux is the slope over the last 5 s, in kg/s") {
    RunningFlux q;
    CHECK_FALSE(q.kg_s());  // nothing yet
    // 250 g/s after t = 10 s, still before: the window at t = 20 s holds only the flow. 10 Hz.
    for (int i = 0; i <= 200; ++i) {
        const double t = 0.1 * i;
        q.add(t, t < 10 ? 100.0 : 100.0 + 250.0 * (t - 10));
        if (i == 3) CHECK_FALSE(q.kg_s());  // fewer than 5 readings
    }
    REQUIRE(q.kg_s());
    CHECK(*q.kg_s() == Approx(0.25).epsilon(1e-12));  // an exact line: exact up to rounding
    // Readings at one time only: no slope.
    RunningFlux same;
    for (int i = 0; i < 10; ++i) same.add(1.0, 5.0 + i);
    CHECK_FALSE(same.kg_s());
    // Long recordings: the window slides (the old readings dropped), the slope still that of
    // the last 5 s. 20 g/s, then 40 g/s from t = 500 s.
    RunningFlux slide;
    for (int i = 0; i <= 6000; ++i) {
        const double t = 0.1 * i;
        slide.add(t, t < 500 ? 20.0 * t : 10000.0 + 40.0 * (t - 500));
    }
    CHECK(*slide.kg_s() == Approx(0.04).epsilon(1e-9));
}

TEST_CASE("the live view's end of flow: drained, a clog waited for, a clog that resumes") {
    auto feed = [](DrainDetector& d, double t0, double t1, double m0, double g_s,
                   std::vector<DrainDetector::Verdict>& out) {
        for (double t = t0; t < t1 - 1e-9; t += 0.1) out.push_back(d.add(t, m0 + g_s * (t - t0)));
    };
    // No fill known: 100 g/s for 5 s, then still: ends 3 s after the mass stops.
    {
        DrainDetector d(std::nullopt, 30);
        std::vector<DrainDetector::Verdict> v;
        feed(d, 0, 5, 0, 100, v);
        feed(d, 5, 9, 500, 0, v);
        std::size_t first_end = v.size();
        for (std::size_t i = 0; i < v.size(); ++i)
            if (v[i].end && first_end == v.size()) first_end = i;
        REQUIRE(first_end < v.size());
        CHECK(static_cast<double>(first_end) * 0.1 ==
              Approx(5.0 + 3.0).margin(0.15));  // one reading of slack
        CHECK(v[first_end].reason == "the flow has ended");
    }
    // A fill of 2 kg, stopped at 0.5 kg: a clog, waited for 10 s, then the end with the reason.
    {
        DrainDetector d(2.0, 10);
        std::vector<DrainDetector::Verdict> v;
        feed(d, 0, 5, 0, 100, v);
        feed(d, 5, 20, 500, 0, v);
        int stopped = 0;
        double end_t = -1;
        for (std::size_t i = 0; i < v.size(); ++i) {
            stopped += v[i].event && v[i].event->first == "flow_stopped";
            if (v[i].end && end_t < 0) end_t = 0.1 * static_cast<double>(i);
        }
        CHECK(stopped == 1);
        CHECK(end_t == Approx(5.0 + 10.0).margin(0.15));  // stopped since t = 5 s, waited 10 s
        CHECK_THAT(v[static_cast<std::size_t>(std::lround(end_t * 10))].reason,
                   Catch::Contains("a clog"));
    }
    // The same clog resuming after 6 s: an event, no end.
    {
        DrainDetector d(2.0, 10);
        std::vector<DrainDetector::Verdict> v;
        feed(d, 0, 5, 0, 100, v);
        feed(d, 5, 11, 500, 0, v);
        feed(d, 11, 14, 500, 100, v);
        int resumed = 0, ends = 0;
        for (const auto& x : v)
            resumed += x.event && x.event->first == "flow_resumed", ends += x.end;
        CHECK(resumed == 1);
        CHECK(ends == 0);
    }
}

namespace {

// A loaded host's stamps of lines the balance printed at `t`: each read returns late by a
// fraction of a millisecond to a few, and now and then the host pauses (50-300 ms) and the lines
// printed meanwhile arrive together when it resumes, a millisecond apart. Never early.
std::vector<double> loaded_host_stamps(const std::vector<double>& t, std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::exponential_distribution<double> late(1.0 / 0.001);
    std::uniform_real_distribution<double> u(0, 1), pause(0.05, 0.3);
    std::vector<double> h(t.size());
    double resume = -1, last = -1;
    for (std::size_t i = 0; i < t.size(); ++i) {
        if (t[i] > resume && u(rng) < 0.01) resume = t[i] + pause(rng);
        double s = t[i] + 0.0005 + late(rng);
        if (t[i] < resume) s = std::max(s, resume);
        h[i] = std::max(s, last + 0.0002);
        last = h[i];
    }
    return h;
}

}  // namespace

TEST_CASE("the balance's clock from a loaded host's stamps: the times, a missed line, a restart") {
    Synth s;
    s.jitter_s = 0;  // the balance's own slots, every 0.1 s
    s.hole = {12.0, 2.05};
    std::vector<double> t, m;
    s.make(t, m);
    // A restart on a new phase: the stream came back 43 ms off its old slots after 15 s.
    for (auto& x : t)
        if (x > 15.0) x += 0.043;
    const auto host = loaded_host_stamps(t, 7);
    auto c = balance_clock(host);
    INFO(c.note);
    REQUIRE(c.used);
    CHECK(c.segments == 2);
    // The 2.05 s hole: 20 or 21 slots, by where its edges fall on the summed 0.01 s steps (the
    // line lose_one drops lies inside it).
    CHECK(c.missed >= 20);
    CHECK(c.missed <= 21);
    CHECK(c.period_s == Approx(0.1).margin(2e-6));  // 40 ppm of slack around the exact 0.1 s
    double worst = 0, worst_host = 0;
    for (std::size_t i = 0; i < t.size(); ++i) {
        worst = std::max(worst, std::abs(c.t_s[i] - t[i]));
        worst_host = std::max(worst_host, host[i] - t[i]);
    }
    INFO("the host's stamps up to " << worst_host << " s late; the clock's times " << worst);
    CHECK(worst_host > 0.05);  // the pauses are there
    CHECK(worst < 0.002);      // the clock's offset is the median lateness, about 1.2 ms
    CHECK(c.jitter_max_s > 0.05);
    // Stamps of no one cadence (poll answers, a spreadsheet's rows) are kept as they are.
    std::mt19937_64 rng(3);
    std::uniform_real_distribution<double> step(0.05, 0.25);
    std::vector<double> irregular{0.0};
    for (int i = 0; i < 200; ++i) irregular.push_back(irregular.back() + step(rng));
    auto ir = balance_clock(irregular);
    CHECK_FALSE(ir.used);
    CHECK(ir.t_s == irregular);
    CHECK(ir.note.find("no one cadence") != std::string::npos);
    auto few = balance_clock({0.0, 0.1, 0.2});
    CHECK_FALSE(few.used);
    CHECK(few.note.find("too few") != std::string::npos);
}

TEST_CASE("on a loaded host the balance's clock keeps the 95 % interval's coverage") {
    // 400 records with the balance's noise of sim-scale (0.02 g, its filter), stamped by a loaded
    // host (loaded_host_stamps). On the balance's clock, with its period's error carried into
    // Q's, the interval must hold the true Q in 93-99 % (the bound; the binomial spread
    // of 400 is 1.1 points). On the host's stamps it is printed for comparison, not asserted.
    int n = 400, in_clock = 0, in_host = 0;
    for (int i = 0; i < n; ++i) {
        Synth s;
        s.seed = 9000 + static_cast<std::uint64_t>(i);
        s.jitter_s = 0;
        s.spike = false;
        std::vector<double> t, m;
        s.make(t, m);
        const auto host = loaded_host_stamps(t, s.seed);
        auto c = balance_clock(host);
        INFO("seed " << s.seed << ": " << c.note);
        REQUIRE(c.used);
        auto r = analyse_flux(c.t_s, m, std::nullopt, {}, s.fill_kg);
        carry_clock_error(r, c);
        REQUIRE(r.ok);
        in_clock += std::abs(r.Q_kg_s - s.Q_kg_s) <= r.Q_ci95_kg_s;
        auto h = analyse_flux(host, m, std::nullopt, {}, s.fill_kg);
        REQUIRE(h.ok);
        in_host += std::abs(h.Q_kg_s - s.Q_kg_s) <= h.Q_ci95_kg_s;
    }
    const double frac = static_cast<double>(in_clock) / n;
    INFO("coverage on the balance's clock " << frac << ", on the host's stamps "
                                            << static_cast<double>(in_host) / n);
    CHECK(frac >= 0.93);
    CHECK(frac <= 0.99);
}

TEST_CASE("fast flows at 10 Hz: the steady stretch of a short flow, flagged short_flow") {
    // The paper's largest apertures pass 3-6 kg/s: a 6 kg fill drains in 1-2 s, and the 0.5-2 kg
    // mass window holds 2-5 samples at 10 Hz (it used to fail: "no window with at least 5
    // samples"). The steady stretch of the flow is fitted instead; its interval must hold the
    // true Q, and Q must be within 3 % at 3 and 4 kg/s. At 6 kg/s the stretch holds 7 samples
    // and the filtered onset of the stream's impact force (1.5 kg through the 0.15 s filter)
    // still bends it: within 5 %, its interval wide (1 degree of freedom). Measured when
    // written: 2.983 ± 0.30, 3.958 ± 0.58, 5.859 ± 1.34 kg/s (a fixed 0.4 s onset skip and an
    // end at 80 % of the discharge gave 2.953 ± 0.73, 3.887 ± 1.29, 5.652 ± 2.74).
    for (double Q : {3.0, 4.0, 6.0}) {
        Synth s;
        s.Q_kg_s = Q;
        s.fill_kg = 6.0;
        s.duration = 6.0;
        s.spike = false;
        s.lose_one = false;
        auto r = run(s);
        INFO("Q = " << Q << ": " << r.message << " -> " << r.Q_kg_s << " ± " << r.Q_ci95_kg_s
                    << " from " << r.n << " samples");
        REQUIRE(r.ok);
        CHECK(r.rule == WindowRule::steady_stretch);
        CHECK(std::find(r.flags.begin(), r.flags.end(), "short_flow") != r.flags.end());
        CHECK(r.message.find("short_flow") != std::string::npos);
        CHECK(r.classification == FlowClass::drained);
        CHECK(r.n >= 5);
        CHECK(std::abs(r.Q_kg_s - Q) <= r.Q_ci95_kg_s);
        CHECK(r.Q_kg_s == Approx(Q).epsilon(Q < 5 ? 0.03 : 0.05));
        if (std::abs(r.curvature) > curvature_flag)
            CHECK(std::find(r.flags.begin(), r.flags.end(), "curved_window") != r.flags.end());
        no_nan(r);
    }
}

TEST_CASE("a tare mid-flow: found against the reading's noise, stitched back to the flow") {
    // 10 Hz, 0.25 kg/s from 2 s, noise 0.05 g (5e-5 kg); the Tare key at 12 s takes the load
    // off the display.
    std::mt19937_64 rng(11);
    std::normal_distribution<double> noise(0.0, 5e-5);
    std::vector<double> t, clean, tared;
    double tare = 0;
    for (int i = 0; i < 300; ++i) {
        const double ti = 0.1 * i;
        const double m = 0.25 * std::max(0.0, ti - 2.0);
        if (i == 120) tare = m;  // pressed at 12 s
        const double e = noise(rng);
        t.push_back(ti);
        clean.push_back(m + e);
        tared.push_back(m + e - tare);
    }
    // The noise from second differences: within 25 % of 5e-5. At 300 samples the estimate
    // spreads by 8 % (measured over 1000 seeds of pure noise, its mean 1.003 of the truth):
    // three of that. The slope and the one opening kink do not enter.
    CHECK(siloflux::analysis::reading_noise(clean, 1e-5) == Approx(5e-5).epsilon(0.25));
    CHECK(siloflux::analysis::reading_noise(std::vector<double>(50, 1.0), 1e-5) ==
          1e-5);  // the floor

    CHECK(siloflux::analysis::find_tare_steps(t, clean, 1e-5)
              .empty());  // flow, onset and all: no tare
    const auto steps = siloflux::analysis::find_tare_steps(t, tared, 1e-5);
    REQUIRE(steps.size() == 1);
    CHECK(steps[0].index == 120);
    CHECK(steps[0].t_s == Approx(12.0));
    // The offset: the load at 12 s (2.5 kg) to within the noise of the readings it is made
    // from (a few times 5e-5 kg) and the local slope's error over one interval.
    CHECK(steps[0].offset == Approx(2.5).margin(3e-4));
    const auto stitched = siloflux::analysis::stitch_tares(tared, steps);
    double worst = 0;
    for (std::size_t i = 0; i < t.size(); ++i)
        worst = std::max(worst, std::abs(stitched[i] - clean[i]));
    CHECK(worst < 3e-4);  // the offset's error, the same for every later sample

    // Rules: a fall of more than 10 sigma from a load of more than 10 sigma, to under a fifth.
    CHECK(siloflux::analysis::is_tare_step(1.0, 0.0, 0.01));
    CHECK_FALSE(siloflux::analysis::is_tare_step(1.0, 0.5, 0.01));    // half the load: not a tare
    CHECK_FALSE(siloflux::analysis::is_tare_step(0.05, 0.0, 0.01));   // no load to take off
    CHECK_FALSE(siloflux::analysis::is_tare_step(0.5, 0.45, 0.001));  // a small fall
    CHECK(siloflux::analysis::is_tare_step(2.0, -0.3, 0.01));         // the container lifted, too
}
