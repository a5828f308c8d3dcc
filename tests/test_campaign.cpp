// Campaign analysis, the flux laws and the aperture profiles, against the paper's numbers and
// against campaigns generated from known laws.
#include <catch2/catch.hpp>

#include <cmath>
#include <random>

#include "analysis/campaign.hpp"
#include "analysis/flux_laws.hpp"
#include "analysis/least_squares.hpp"
#include "analysis/profiles.hpp"

using namespace siloflux::analysis;

namespace {

// The paper's grains (Table S1) and apertures (Table S2), D/d within [lo, hi].
struct GrainDef {
    const char* name;
    double d_mm, rho, phi_cyl;
};
const GrainDef grains[] = {{"glass-0.26", 0.26, 2520, 0.61},
                           {"glass-0.55", 0.55, 2500, 0.60},
                           {"glass-1.15", 1.15, 2540, 0.60},
                           {"glass-2.10", 2.10, 2560, 0.61},
                           {"glass-4.25", 4.25, 2510, 0.60}};
const double apertures_mm[] = {2.0,  2.5,  3.3,  4.0,  4.7,  5.0,  5.6,  6.7,  7.2,  8.0,  8.7,
                               9.5,  10.0, 11.0, 11.9, 12.7, 14.3, 16.0, 17.5, 18.5, 20.0, 21.0,
                               22.0, 24.0, 25.5, 27.0, 30.0, 33.4, 35.0, 42.0, 50.0, 60.0, 70.0};

// Trials whose Q follows `F(D, d)` times Q_ff(phi_ff), each with relative noise `noise`.
template <class Fn>
std::vector<TrialQ> campaign(Fn F, double phi_ff, double noise, double lo, double hi, int repeats,
                             std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> n01(0, 1);
    std::vector<TrialQ> out;
    std::int64_t id = 1;
    for (const auto& g : grains)
        for (double D_mm : apertures_mm) {
            double x = D_mm / g.d_mm;
            if (x < lo || x > hi) continue;
            for (int k = 0; k < repeats; ++k) {
                TrialQ t;
                t.trial_id = id++;
                t.grain = g.name;
                t.d_m = g.d_mm / 1000;
                t.D_m = D_mm / 1000;
                t.rho_kg_m3 = g.rho;
                t.phi_cyl = g.phi_cyl;
                double q = F(t.D_m, t.d_m, t) * free_fall_flux_kg_s(t.D_m, t.rho_kg_m3, phi_ff);
                t.Q_kg_s = q * (1 + noise * n01(rng));
                t.Q_se_kg_s = q * noise;
                out.push_back(t);
            }
        }
    return out;
}

}  // namespace

TEST_CASE("the paper's saturation values of Beverloo and Benyamine against Q_ff") {
    // S.VI: 4 C phi_b / (pi phi_ff) = 0.806 and C' phi_b / phi_ff = 0.818 for phi_b = 0.60,
    // phi_ff = 0.55 (3 decimals, as printed).
    CHECK(beverloo_saturation(0.58, 0.60, 0.55) == Approx(0.806).margin(0.0005));
    CHECK(benyamine_saturation(0.75, 0.60, 0.55) == Approx(0.818).margin(0.0005));
    // And the laws reach them at large D/d.
    FluxPoint far{10.0, 1e-4, 2500, 0.60, 0, 0};
    CHECK(law_F(Law::beverloo, {0.58, 1.5}, far, 0.55) == Approx(0.806).margin(0.001));
    CHECK(law_F(Law::benyamine, {0.75, 0.96, 0.09}, far, 0.55) == Approx(0.818).margin(0.001));
    CHECK(law_F(Law::exponential, {13}, far, 0.55) == Approx(1.0));
    CHECK(law_F(Law::two_parameter, {-0.63, 1.2}, far, 0.55) == Approx(1.0).margin(1e-3));
}

TEST_CASE("free-fall profile: centreline 5/4 sqrt(gD), aperture mean sqrt(gD)") {
    const double D = 0.02, g = 9.81;
    CHECK(free_fall_velocity(0, D) == Approx(1.25 * std::sqrt(g * D)));
    CHECK(free_fall_velocity(D / 2, D) == 0.0);
    // (2/R^2) int_0^R u r dr by the midpoint rule on 20000 rings: the singular slope at the rim
    // limits the accuracy to about 1e-5.
    const int N = 20000;
    double R = D / 2, s = 0;
    for (int i = 0; i < N; ++i) {
        double r = (i + 0.5) * R / N;
        s += free_fall_velocity(r, D) * r * (R / N);
    }
    CHECK(2 * s / (R * R) == Approx(std::sqrt(g * D)).epsilon(1e-4));
}

TEST_CASE("packing profile: the closed-form aperture average equals the integral") {
    const double D = 0.01, phi = 0.56;
    for (double l : {0.001, 0.0012, 0.002, 0.004}) {
        const int N = 20000;
        double R = D / 2, s = 0;
        for (int i = 0; i < N; ++i) {
            double r = (i + 0.5) * R / N;
            s += packing_profile(r, D, phi, l) * r * (R / N);
        }
        INFO("l = " << l);
        CHECK(2 * s / (R * R) == Approx(packing_profile_average(D, phi, l)).epsilon(1e-6));
    }
    // S.V: the kinetic mean free path is about 0.2 d at phi = 0.56.
    CHECK(kinetic_mean_free_path(0.001, 0.56) / 0.001 == Approx(0.21).margin(0.01));
}

namespace {

// A bin's mean of phi(r) over its annulus (width d/2 about r_c, cut at 0 and R): what the DEM's
// binned profile measures, by the midpoint rule on 2000 rings.
double bin_mean(double rc, double d, double D, double phi_ff, double l) {
    const double a = std::max(0.0, rc - d / 4), b = std::min(D / 2, rc + d / 4);
    const int N = 2000;
    double s = 0, w = 0;
    for (int i = 0; i < N; ++i) {
        const double r = a + (i + 0.5) * (b - a) / N;
        s += packing_profile(r, D, phi_ff, l) * r;
        w += r;
    }
    return s / w;
}

}  // namespace

TEST_CASE("phi(x) = phi_ff [1 - exp(-x/l)]: phi_ff and l/d recovered from binned profiles") {
    // Profiles binned as the DEM bins them (d/2 wide, centred on m d/2) at D/d = 3 .. 17.5, from
    // phi_ff = 0.57 and l = 1.4 d (not the paper's 0.56 and 1.2: the fit must find them).
    const double d = 0.004, phi_ff = 0.57, l = 1.4 * d;
    std::vector<PackingProfile> profiles;
    for (double ratio : {3.0, 5.0, 7.5, 10.0, 12.5, 17.5}) {
        PackingProfile p{ratio * d, d, {}, {}};
        for (int m = 0; m <= static_cast<int>(std::floor(ratio)); ++m) {
            p.r_m.push_back(m * d / 2);
            p.phi.push_back(bin_mean(m * d / 2, d, p.D_m, phi_ff, l));
        }
        profiles.push_back(p);
    }
    auto f = fit_wall_normal_packing(profiles);
    INFO(f.message);
    REQUIRE(f.ok);
    // The fit compares a bin's mean with the profile at the bin's centroid: for a bin d/2 wide
    // over a profile that bends on the scale l = 1.4 d, that costs under 1 % (checked: 0.3 %).
    CHECK(f.params[0] == Approx(phi_ff).epsilon(0.01));
    CHECK(f.params[1] == Approx(1.4).epsilon(0.02));
    CHECK(f.rmse < 0.005);
    // Too few points, and profiles whose lengths disagree, are refused in words.
    auto few = fit_wall_normal_packing({PackingProfile{2 * d, d, {0.0, d / 2}, {0.3}}});
    CHECK_FALSE(few.ok);
    CHECK(few.message.find("2 radii and 1 values") != std::string::npos);
}

TEST_CASE("<phi>_A's area-average formula: phi_ff and l/d recovered, with errors that cover") {
    // <phi>_A from phi_ff = 0.55, l = 0.9 d at D/d = 2.5 .. 17.5, with 0.005 of Gaussian noise:
    // the fitted values within 3 standard errors of the truth (a 0.3 % chance to fail for an
    // honest standard error; the seed is fixed, so the test is repeatable).
    std::mt19937 rng(7);
    std::normal_distribution<double> noise(0, 0.005);
    std::vector<double> ratio, phi;
    for (double x : {2.5, 3.75, 5.0, 7.5, 10.0, 12.5, 15.0, 17.5}) {
        ratio.push_back(x);
        phi.push_back(0.55 * packing_average_ratio(x / 0.9) + noise(rng));
    }
    auto f = fit_packing_average(ratio, phi);
    INFO(f.message);
    REQUIRE(f.ok);
    CHECK(std::abs(f.params[0] - 0.55) < 3 * f.se[0]);
    CHECK(std::abs(f.params[1] - 0.9) < 3 * f.se[1]);
    CHECK(f.se[1] < 0.2);  // determined: eight points over D/d 2.5 - 17.5
    CHECK_FALSE(fit_packing_average({5.0}, {0.5, 0.4}).ok);
}

TEST_CASE("<u_z>_A / sqrt(gD) = 1 - (D/d)^beta: beta recovered") {
    std::mt19937 rng(11);
    std::normal_distribution<double> noise(0, 0.01);
    std::vector<double> ratio, u;
    for (double x : {2.5, 3.75, 5.0, 7.5, 10.0, 12.5, 15.0, 17.5}) {
        ratio.push_back(x);
        u.push_back(1 - std::pow(x, -0.8) + noise(rng));
    }
    auto f = fit_velocity_ratio(ratio, u);
    INFO(f.message);
    REQUIRE(f.ok);
    CHECK(std::abs(f.params[0] + 0.8) < 3 * f.se[0]);
    CHECK(f.se[0] < 0.05);
    auto one = fit_velocity_ratio({5.0}, {0.7});
    CHECK_FALSE(one.ok);
    CHECK(one.message.find("1 point for 1 parameter is too few") != std::string::npos);
}

TEST_CASE("campaign from F = 1 - exp(-D/13d), 3 % noise, D/d 4-160: n and phi_ff recovered") {
    auto trials =
        campaign([](double D, double d, const TrialQ&) { return 1 - std::exp(-D / (13 * d)); },
                 0.55, 0.03, 4, 160, 3, 42);
    REQUIRE(trials.size() > 150);
    auto r = analyse_campaign(trials);
    REQUIRE(r.ok);
    REQUIRE(r.phi_ff.joint);
    const auto& j = *r.phi_ff.joint;
    REQUIRE(j.ok);
    // The bounds: n = 13 +- 0.5, phi_ff within 0.005.
    CHECK(j.n == Approx(13).margin(0.5));
    CHECK(j.phi_ff == Approx(0.55).margin(0.005));
    // The paper's estimate from D/d > 50 sits low by its stated bias (within 0.005 noise).
    REQUIRE(r.phi_ff.large_D);
    const auto& L = *r.phi_ff.large_D;
    // The default is the bias-corrected value: within the noise of the true 0.55, where the
    // plain mean sits low.
    CHECK(r.phi_ff.method == "D/d > 50, bias-corrected (n = 13)");
    CHECK(L.value < 0.55);
    CHECK(L.bias > 0.002);
    CHECK(L.corrected == Approx(L.value + L.bias));
    CHECK(r.phi_ff.value == Approx(L.corrected));
    CHECK(r.phi_ff.value == Approx(0.55).margin(0.005));
    CampaignConfig plain;
    plain.phi_ff_plain_mean = true;
    auto rp = analyse_campaign(trials, plain);
    CHECK(rp.phi_ff.method == "D/d > 50, plain mean");
    CHECK(rp.phi_ff.value == Approx(L.value));
    // The exponential fitted with the chosen phi_ff: its RMSE is about the 3 % noise over sqrt(3).
    const auto& e = r.fits[0];
    CHECK(e.name == "exponential");
    REQUIRE(e.ok);
    CHECK(e.rmse < 0.04);
    for (const auto& g : r.groups) {
        CHECK(std::isfinite(g.F));
        CHECK(std::isfinite(g.phi_A_vel));
    }
}

TEST_CASE("each law at one point equals the paper's formula computed by hand") {
    // D = 10 mm, d = 1.15 mm (glass-1.15), rho_g = 2540 kg/m3, phi_b = 0.60, phi_ff = 0.55, g =
    // 9.81: Q_ff = pi D^2/4 rho_g sqrt(gD) phi_ff = 0.0343653515630834 kg/s. Each F below was
    // computed outside siloflux (Python, the formulas of eqs. 1-2, S.VI and the End Matter
    // written out) with the paper's parameters, Mankoc's with C = 0.58, a1 = 0.5, a2 = 0.1.
    const FluxPoint pt{10e-3, 1.15e-3, 2540, 0.60, 0, 0};
    CHECK(free_fall_flux_kg_s(pt.D_m, pt.rho_kg_m3, 0.55) ==
          Approx(0.0343653515630834).epsilon(1e-12));
    const double eps = 1e-12;  // the same arithmetic in another order: rounding only
    CHECK(law_F(Law::exponential, {13}, pt, 0.55) == Approx(0.48772634846533924).epsilon(eps));
    CHECK(law_F(Law::beverloo, {0.58, 1.5}, pt, 0.55) == Approx(0.5018185130185506).epsilon(eps));
    CHECK(law_F(Law::mankoc, {0.58, 0.5, 0.1}, pt, 0.55) ==
          Approx(0.4561084627899132).epsilon(eps));
    CHECK(law_F(Law::benyamine, {0.75, 0.96, 0.09}, pt, 0.55) ==
          Approx(0.4590627882089202).epsilon(eps));
    CHECK(law_F(Law::two_parameter, {-0.63, 1.2}, pt, 0.55) ==
          Approx(0.44363585315537674).epsilon(eps));
}

TEST_CASE("each law's fit recovers parameters away from its starting values") {
    // The data come from the paper's formulas written out here (not law_F), with parameters
    // away from LawInfo::start, so that a fit that does not move cannot pass.
    const double g = 9.81;
    auto hand = [g](Law law, const std::vector<double>& p, double D, double d, double rho,
                    double phi_b, double phi_ff) {
        const double x = D / d, rb = rho * phi_b;
        const double qff = M_PI * D * D / 4 * rho * std::sqrt(g * D) * phi_ff;
        switch (law) {
            case Law::exponential:
                return 1 - std::exp(-x / p[0]);
            case Law::beverloo:
                return p[0] * rb * std::sqrt(g) * std::pow(D - p[1] * d, 2.5) / qff;
            case Law::mankoc:
                return p[0] * rb * std::sqrt(g) * std::pow(D - d, 2.5) *
                       (1 - p[1] * std::exp(-p[2] * (x - 1))) / qff;
            case Law::benyamine:
                return p[0] * M_PI * D * D / 4 * rb * std::sqrt(g * D) *
                       (1 - p[1] * std::exp(-p[2] * x)) / qff;
            case Law::two_parameter: {
                const double l = p[1] * d;
                return (1 - std::pow(x, p[0])) *
                       (1 - 4 * l / D + 8 * l * l / (D * D) * (1 - std::exp(-D / (2 * l))));
            }
        }
        return 0.0;
    };
    struct Case {
        Law law;
        std::vector<double> p;
        double tol;  // relative, per parameter: the data have 0.2 % noise
    };
    const std::vector<Case> cases = {
        {Law::exponential, {15.5}, 0.01},         {Law::beverloo, {0.66, 2.1}, 0.03},
        {Law::mankoc, {0.66, 0.3, 0.15}, 0.05},   {Law::benyamine, {0.64, 0.8, 0.14}, 0.03},
        {Law::two_parameter, {-0.85, 1.7}, 0.03},
    };
    for (const auto& c : cases) {
        const auto& start = law_info(c.law).start;
        for (std::size_t i = 0; i < c.p.size(); ++i)  // at least 10 % from where the fit starts
            REQUIRE(std::abs(c.p[i] - start[i]) > 0.1 * std::abs(start[i]));
        auto trials = campaign(
            [&](double D, double d, const TrialQ& t) {
                return hand(c.law, c.p, D, d, t.rho_kg_m3, t.phi_cyl, 0.55);
            },
            0.55, 0.002, 4, 160, 1, 7);
        CampaignConfig cfg;
        cfg.phi_ff_given = 0.55;
        auto r = analyse_campaign(trials, cfg);
        REQUIRE(r.ok);
        const auto& f =
            *std::find_if(r.fits.begin(), r.fits.end(), [&](auto& x) { return x.law == c.law; });
        INFO(f.name << " " << f.message);
        REQUIRE(f.ok);
        for (std::size_t i = 0; i < c.p.size(); ++i)
            CHECK(f.params[i] == Approx(c.p[i]).epsilon(c.tol));
        CHECK(f.rmse < 0.01);
    }
}

TEST_CASE("a fit that does not converge is reported as failed, with the law's name") {
    // Two points for the three parameters of Mankoc cannot be fitted; and a fit stopped by its
    // evaluation budget is not a result either.
    std::vector<FluxPoint> two{{5e-3, 1e-3, 2500, 0.6, 0.3, 0.01},
                               {20e-3, 1e-3, 2500, 0.6, 0.7, 0.01}};
    auto f = fit_law(Law::mankoc, two, 0.55);
    CHECK_FALSE(f.ok);
    CHECK_THAT(f.message, Catch::Contains("mankoc"));
    // A fit stopped by its evaluation budget (3 here, a valley that needs more) is not a result.
    Residuals rosenbrock = [](const Eigen::VectorXd& p, Eigen::VectorXd& r) {
        r[0] = 10 * (p[1] - p[0] * p[0]);
        r[1] = 1 - p[0];
        r[2] = 0.1 * (p[0] + p[1]);
    };
    Eigen::VectorXd p0(2);
    p0 << -1.2, 1.0;
    auto stopped = least_squares(rosenbrock, 3, p0, "the test valley", 3);
    CHECK_FALSE(stopped.ok);
    CHECK_THAT(stopped.message, Catch::Contains("the test valley did not converge"));
    auto done = least_squares(rosenbrock, 3, p0, "the test valley");  // with the full budget
    INFO(done.message);
    CHECK(done.ok);
}

TEST_CASE("campaign edge cases: a single trial, all D < 50 d, never a NaN") {
    TrialQ t{1, "glass-2.10", 0.0021, 0.02, 2560, 0.61, 0.1, 0.001};
    auto r = analyse_campaign({t});
    CHECK_FALSE(r.ok);
    // The analysis says phi_ff is needed; how to give it is the caller's word (a flag on the
    // command line, a parameter in the HTTP API: test_cli and the dashboard's test).
    CHECK(r.needs_phi_ff);
    CHECK_THAT(r.message, Catch::Contains("phi_ff has to be given"));
    CampaignConfig given;
    given.phi_ff_given = 0.56;
    auto r2 = analyse_campaign({t}, given);
    REQUIRE(r2.ok);
    CHECK(r2.phi_ff.method == "given");
    REQUIRE(r2.groups.size() == 1);
    CHECK(std::isfinite(r2.groups[0].F));
    for (const auto& f : r2.fits) CHECK_FALSE(f.ok);  // one point fits nothing
    // All D/d below 50: phi_ff from the joint fit, and the output says so.
    auto small =
        campaign([](double D, double d, const TrialQ&) { return 1 - std::exp(-D / (13 * d)); },
                 0.55, 0.01, 4, 45, 3, 9);
    auto r3 = analyse_campaign(small);
    REQUIRE(r3.ok);
    CHECK(r3.phi_ff.method == "joint fit");
    CHECK_FALSE(r3.phi_ff.large_D);
    CHECK(r3.phi_ff.value == Approx(0.55).margin(0.01));
    CHECK(analyse_campaign({}).message.find("no analysed trials") != std::string::npos);
    CampaignConfig bad;
    bad.phi_ff_given = 1.5;
    CHECK_THROWS_AS(analyse_campaign({t}, bad), std::invalid_argument);
}

namespace {
// One trial of 2 mm glass (2500 kg/m3) through D_mm with its Q and standard error.
TrialQ glass_trial(std::int64_t id, double D_mm, double Q, double se) {
    TrialQ t;
    t.trial_id = id;
    t.grain = "glass";
    t.d_m = 0.002;
    t.D_m = D_mm / 1000;
    t.rho_kg_m3 = 2500;
    t.Q_kg_s = Q;
    t.Q_se_kg_s = se;
    return t;
}
}  // namespace

TEST_CASE(
    "a group's error is never smaller than its trials' own errors imply, and few trials are "
    "flagged") {
    const auto trial = glass_trial;
    CampaignConfig cfg;
    cfg.phi_ff_given = 0.56;
    // Two trials that happen to agree to 1e-4 of their own errors of 0.01: the spread says
    // 5e-5, their errors sqrt(2) 0.01 / 2 = 0.00707. The error is the larger.
    // Three trials spread by 0.1 with errors of 0.001: the spread, 0.1 / sqrt(3), is larger.
    auto r = analyse_campaign(
        {trial(1, 20, 1.0, 0.01), trial(2, 20, 1.0001, 0.01), trial(3, 30, 1.0, 0.001),
         trial(4, 30, 1.1, 0.001), trial(5, 30, 1.2, 0.001)},
        cfg);
    REQUIRE(r.groups.size() == 2);
    const auto& two = r.groups[0].n == 2 ? r.groups[0] : r.groups[1];
    const auto& three = r.groups[0].n == 3 ? r.groups[0] : r.groups[1];
    // (Closed forms; the tolerance is rounding.)
    CHECK(two.Q_se == Approx(std::sqrt(2.0) * 0.01 / 2).epsilon(1e-12));
    CHECK(two.Q_se_basis == ErrorBasis::within_trials);
    CHECK(two.Q_se_between == Approx(0.0001 / std::sqrt(2.0) / std::sqrt(2.0)).epsilon(1e-9));
    CHECK(two.few_trials);
    CHECK(three.Q_se == Approx(0.1 / std::sqrt(3.0)).epsilon(1e-9));
    CHECK(three.Q_se_basis == ErrorBasis::between_trials);
    CHECK_FALSE(three.few_trials);
    // F's error follows: never below the trials' own.
    CHECK(two.F_se == Approx(two.Q_se / two.Q_ff).epsilon(1e-12));
}

TEST_CASE("a group beyond random close packing or with F above 1.2 is flagged, the cause named") {
    // (A wrong grain or aperture recorded does this: Q of a 20 mm aperture filed under 16 mm.)
    auto trial = [](std::int64_t id, double D_mm, double Q) {
        return glass_trial(id, D_mm, Q, 1e-4);
    };
    CampaignConfig cfg;
    cfg.phi_ff_given = 0.45;
    auto base = [](double D_mm) {  // <phi>_A = Q / (A rho_g sqrt(gD))
        const double D = D_mm / 1000;
        return M_PI * D * D / 4 * 2500 * std::sqrt(g_m_s2 * D);
    };
    const double q_dense = 0.70 * base(20);                               // <phi>_A 0.70
    const double q_fast = 1.25 * free_fall_flux_kg_s(0.030, 2500, 0.45);  // F 1.25
    const double q_fine = 0.80 * free_fall_flux_kg_s(0.040, 2500, 0.45);  // F 0.80
    auto r = analyse_campaign(
        {trial(1, 20, q_dense), trial(2, 20, q_dense), trial(3, 30, q_fast), trial(4, 40, q_fine)},
        cfg);
    REQUIRE(r.groups.size() == 3);
    const auto& dense = r.groups[0];
    const auto& fast = r.groups[1];
    const auto& fine = r.groups[2];
    REQUIRE(dense.implausible.size() == 2);  // denser than packing allows, and F above 1.2
    CHECK(dense.phi_A == Approx(0.70).epsilon(1e-9));
    CHECK_THAT(dense.implausible[0], Catch::Contains("above random close packing (0.64)"));
    CHECK_THAT(dense.implausible[0], Catch::Contains("trials 1, 2"));
    CHECK_THAT(dense.implausible[0], Catch::Contains("likely wrong"));
    REQUIRE(fast.implausible.size() == 1);
    CHECK(fast.phi_A < random_close_packing);
    CHECK(fast.F == Approx(1.25).epsilon(1e-9));
    CHECK_THAT(fast.implausible[0], Catch::Contains("F = 1.25 is above 1.2"));
    CHECK_THAT(fast.implausible[0], Catch::Contains("trial 3 is"));
    CHECK(fine.implausible.empty());
}

TEST_CASE("a law's curve: F at each D/d as law_F gives it for any grain, from lo to hi") {
    // Published-like parameters for each law (exponential n, Beverloo C k, Mankoc C a1 a2,
    // Benyamine C' a1 a2, two-parameter beta l).
    const std::vector<std::pair<Law, std::vector<double>>> laws{{Law::exponential, {13}},
                                                                {Law::beverloo, {0.58, 1.4}},
                                                                {Law::mankoc, {0.58, 0.5, 0.1}},
                                                                {Law::benyamine, {0.75, 0.5, 0.05}},
                                                                {Law::two_parameter, {-0.63, 1.2}}};
    for (const auto& [law, p] : laws) {
        const auto c = law_curve(law, p, 0.62, 0.56, 2.0, 80.0, 41);
        REQUIRE(c.ratio.size() == 41);
        REQUIRE(c.F.size() == 41);
        CHECK(c.ratio.front() == 2.0);
        CHECK(c.ratio.back() == Approx(80.0).epsilon(1e-14));  // (pow rounds)
        for (std::size_t i = 1; i < c.ratio.size(); ++i)       // evenly spaced in log(D/d)
            CHECK(std::log(c.ratio[i] / c.ratio[i - 1]) == Approx(std::log(40.0) / 40));
        // The same F for a 3 mm steel grain: d and the density cancel against Q_ff (to
        // rounding: 1e-12).
        for (std::size_t i = 0; i < c.ratio.size(); i += 10) {
            FluxPoint pt;
            pt.d_m = 3e-3;
            pt.D_m = c.ratio[i] * pt.d_m;
            pt.rho_kg_m3 = 7800;
            pt.phi_b = 0.62;
            CHECK(c.F[i] == Approx(law_F(law, p, pt, 0.56)).epsilon(1e-12).margin(1e-15));
        }
    }
}
