// The mini-DEM against LIGGGHTS on the same silo deck: the same grains, contact model, time step
// and discharge (no recycling, since LIGGGHTS does not recycle). Prints, for interleaved repeated
// runs, both throughputs in particle-steps per second and their ratio, both peak memories, and Q
// from both with their standard errors.
//
//   bench_liggghts [--grains 2000] [--D 10,14] [--d 2] [--silo-d 40] [--discharge-s 1.5]
//                  [--seeds 1,2] [--repeats 1] [--threads 1] [--fill rain|pack] [--keep DIR]
//
// --fill pack gives the mini-DEM LIGGGHTS' fill (every grain at once, falling for --fill-s before
// its settling test), so both engines fill alike; rain (the default) rains its grains in.
//
// Needs `liggghts` on the PATH (Debian package liggghts, installed by scripts/setup.sh) and the
// siloflux binary next to this one.
#include <fcntl.h>
#include <fmt/format.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "analysis/flux_fit.hpp"
#include "pipeline/dem_runner.hpp"
#include "pipeline/liggghts.hpp"

namespace fs = std::filesystem;
using namespace siloflux;

namespace {

struct Child {
    int status = -1;
    double wall_s = 0;
    long maxrss_kb = 0;
    std::string out;
};

// (LIGGGHTS 3.8 crashes reading an STL with -screen none: its screen goes to a file.)
// Runs argv in `dir` with stdout captured (stderr to /dev/null); its own peak RSS via wait4.
Child spawn(const std::vector<std::string>& argv, const std::string& dir) {
    int fds[2];
    if (pipe(fds) != 0) throw std::runtime_error("pipe failed");
    auto t0 = std::chrono::steady_clock::now();
    pid_t pid = fork();
    if (pid == 0) {
        if (!dir.empty() && chdir(dir.c_str()) != 0) _exit(126);
        dup2(fds[1], STDOUT_FILENO);
        int devnull = ::open("/dev/null", O_WRONLY);
        if (devnull >= 0) dup2(devnull, STDERR_FILENO);
        close(fds[0]);
        close(fds[1]);
        std::vector<char*> a;
        for (const auto& s : argv) a.push_back(const_cast<char*>(s.c_str()));
        a.push_back(nullptr);
        execvp(a[0], a.data());
        _exit(127);
    }
    close(fds[1]);
    Child c;
    char buf[4096];
    ssize_t n;
    while ((n = read(fds[0], buf, sizeof buf)) > 0) c.out.append(buf, static_cast<std::size_t>(n));
    close(fds[0]);
    rusage ru{};
    wait4(pid, &c.status, 0, &ru);
    c.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    c.maxrss_kb = ru.ru_maxrss;
    return c;
}

// A bad option value: its message, and exit status 2.
struct BadOption : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// The value of option `k`: a finite number, whole if `whole`, within [lo, hi].
double number(const std::string& k, const std::string& text, bool whole, double lo, double hi) {
    char* end = nullptr;
    const double v = text.empty() ? NAN : std::strtod(text.c_str(), &end);
    const bool ok = !text.empty() && end && *end == '\0' && std::isfinite(v) &&
                    (!whole || v == std::floor(v)) && v >= lo && v <= hi;
    auto show = [](double x) {
        return x == std::floor(x) ? fmt::format("{:.0f}", x) : fmt::format("{}", x);
    };
    if (!ok)
        throw BadOption(fmt::format("{} takes {} from {} to {}, not '{}'", k,
                                    whole ? "a whole number" : "a number", show(lo), show(hi),
                                    text));
    return v;
}

// A comma-separated list of such values, at least one.
std::vector<double> numbers(const std::string& k, const std::string& s, bool whole, double lo,
                            double hi) {
    std::vector<double> v;
    std::stringstream ss(s);
    std::string item;
    while (std::getline(ss, item, ',')) v.push_back(number(k, item, whole, lo, hi));
    if (v.empty() || (!s.empty() && s.back() == ','))
        throw BadOption(fmt::format("{} takes a list such as 1,2, not '{}'", k, s));
    return v;
}

double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty()      ? NAN
           : v.size() % 2 ? v[v.size() / 2]
                          : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

struct Run {
    double ps = 0, wall = 0, rss_mb = 0, Q = NAN, Q_se = NAN;
    // The analysis' verdict on the discharge: only a steady one enters the Q comparison. A small
    // aperture can clog (an arch forms and the flow stops, in either engine): a result of that
    // run, counted apart, not a Q of zero.
    std::string cls = "steady";
    double phi_A = NAN,
           uphi_A = NAN;  // the aperture fields over the same interval: <phi>_A, <u_z phi>_A
};

void read_fields(const nlohmann::json& ap, Run& r) {
    if (ap.is_object() && ap["phi_A"].is_number() && ap["uphi_A_m_s"].is_number())
        r.phi_A = ap["phi_A"].get<double>(), r.uphi_A = ap["uphi_A_m_s"].get<double>();
}

Run run_mini(const std::string& siloflux, const pipeline::DemArgs& a) {
    std::vector<std::string> argv = {siloflux,
                                     "dem",
                                     "run",
                                     "--d",
                                     fmt::format("{}", a.d_mm),
                                     "--D",
                                     fmt::format("{}", a.D_mm),
                                     "--silo-d",
                                     fmt::format("{}", a.silo_d_mm),
                                     "--grains",
                                     std::to_string(*a.grains),
                                     "--discharge-s",
                                     fmt::format("{}", a.discharge_s),
                                     "--seed",
                                     std::to_string(a.seed),
                                     "--threads",
                                     std::to_string(a.threads),
                                     "--no-recycle",
                                     "--json"};
    if (a.fill == sim::dem::SiloConfig::FillMode::pack)
        argv.insert(argv.end(), {"--fill", "pack", "--fall-s", fmt::format("{}", a.fall_s)});
    auto c = spawn(argv, "");
    // Exit status 1 with its JSON is a run whose discharge gave no window for Q (one too short
    // for it, as a throughput-only run): its throughput counts, its Q is not there.
    auto j = nlohmann::json::parse(c.out, nullptr, false);
    const bool no_window =
        WIFEXITED(c.status) && WEXITSTATUS(c.status) == 1 && j.is_object() && j["Q_kg_s"].is_null();
    if (c.status != 0 && !no_window) {
        std::string cmd;
        for (const auto& w : argv) cmd += (cmd.empty() ? "" : " ") + w;
        throw std::runtime_error(
            fmt::format("the mini-DEM run failed (exit status {}); run it by hand to see why: {}",
                        WIFEXITED(c.status) ? WEXITSTATUS(c.status) : -1, cmd));
    }
    if (j.is_discarded()) throw std::runtime_error("the mini-DEM run printed no JSON");
    Run r;
    r.ps = j["particle_steps"].get<double>();
    r.wall = j["wall_s"].get<double>();
    r.rss_mb = static_cast<double>(c.maxrss_kb) / 1024.0;
    if (j["Q_kg_s"].is_number())
        r.Q = j["Q_kg_s"].get<double>(), r.Q_se = j["Q_se_kg_s"].get<double>();
    if (j["classification"].is_string()) r.cls = j["classification"].get<std::string>();
    read_fields(j["aperture"], r);
    return r;
}

Run run_liggghts(const std::string& siloflux, const pipeline::DemArgs& a, double fill_s,
                 const fs::path& dir) {
    fs::remove_all(dir);
    auto deck = pipeline::make_liggghts_deck(a, fill_s);
    // As `liggghts export` writes it: its files, manifest and the folders it writes into.
    pipeline::write_deck(deck, dir.string(), true);
    auto c = spawn({"liggghts", "-in", "in.silo", "-log", "log.lammps", "-screen", "screen.txt"},
                   dir.string());
    if (c.status != 0)
        throw std::runtime_error(
            fmt::format("liggghts failed in {} (see its log.lammps)", dir.string()));
    Run r;
    r.rss_mb = static_cast<double>(c.maxrss_kb) / 1024.0;
    // The engine's own loop times (set-up and file writing excluded, as for the mini-DEM's
    // wall_s), and its particle-steps: the fill at constant N, the discharge from the mass left.
    std::ifstream log(dir / "log.lammps");
    std::string line;
    std::regex loop("Loop time of ([0-9.eE+-]+) on \\d+ procs for (\\d+) steps with (\\d+) atoms");
    std::vector<std::array<double, 3>> loops;
    std::smatch m;
    while (std::getline(log, line))
        if (std::regex_search(line, m, loop))
            loops.push_back({std::stod(m[1]), std::stod(m[2]), std::stod(m[3])});
    // (the insertion's one step and the fill, at constant N; then the discharge, in one run or
    // more: the deck writes a slice between them)
    if (loops.size() < 3)
        throw std::runtime_error(fmt::format("{}: expected at least 3 runs in log.lammps, found {}",
                                             dir.string(), loops.size()));
    const double m_grain = a.rho * M_PI / 6 * std::pow(a.d_mm / 1000, 3);
    const double dt = deck.manifest["dt_s"], every = deck.manifest["print_every"];
    const long open_step = deck.manifest["open_step"];
    std::ifstream mf(dir / "mass.txt");
    std::vector<double> t, mo;
    double m0 = NAN, ps_dis = 0;
    while (std::getline(mf, line)) {
        if (line.empty() || line[0] == '#') continue;
        std::istringstream s(line);
        double step = 0, mass = 0;
        s >> step >> mass;
        if (std::isnan(m0)) m0 = mass;
        t.push_back((step - static_cast<double>(open_step)) * dt);
        mo.push_back(m0 - mass);
        ps_dis += mass / m_grain * every;
    }
    r.ps = loops[0][1] * loops[0][2] + loops[1][1] * loops[1][2] + ps_dis;
    r.wall = 0;
    for (const auto& l : loops) r.wall += l[0];
    auto q = analysis::analyse_flux(t, mo, 0.0, pipeline::dem_window(a.discharge_s, a.rate_hz), m0);
    if (q.ok) r.Q = q.Q_kg_s, r.Q_se = q.Q_se_kg_s;
    r.cls = analysis::to_string(q.classification);
    // The aperture fields from its dumps, through the import (a scratch database in the run's
    // folder).
    auto im = spawn({siloflux, "liggghts", "import", dir.string(), "--db",
                     (dir / "import.db").string(), "--json"},
                    "");
    if (im.status != 0)
        throw std::runtime_error(fmt::format("siloflux liggghts import {} failed", dir.string()));
    read_fields(nlohmann::json::parse(im.out)["dem"]["aperture"], r);
    return r;
}

}  // namespace

int main(int argc, char** argv) try {
    std::map<std::string, std::string> opt = {
        {"--grains", "2000"},     {"--D", "10"},      {"--d", "2"},       {"--silo-d", "40"},
        {"--discharge-s", "1.5"}, {"--seeds", "1"},   {"--repeats", "1"}, {"--threads", "1"},
        {"--fill-s", "1.5"},      {"--fill", "rain"}, {"--keep", ""}};
    for (int i = 1; i < argc; ++i) {
        std::string k = argv[i];
        if (k == "--help" || k == "-h") {
            fmt::print(
                "usage: bench_liggghts [--grains N] [--D a,b] [--d mm] [--silo-d mm] "
                "[--discharge-s s] "
                "[--fill-s s] [--seeds 1,2] [--repeats N] [--threads N] [--fill rain|pack] "
                "[--keep DIR]\n");
            return 0;
        }
        if (!opt.count(k) || i + 1 >= argc) {
            fmt::print(stderr, "bench_liggghts: unknown option or missing value: {}\n", k);
            return 2;
        }
        opt[k] = argv[++i];
    }
    // Every value checked before anything runs (the engines check the deck itself: an aperture
    // wider than the silo, say, is refused by the mini-DEM's run).
    std::vector<double> Ds, seeds;
    double d_mm = 0, silo_mm = 0, discharge_s = 0, fill_s = 0;
    int grains = 0, repeats = 0, threads = 0;
    try {
        Ds = numbers("--D", opt["--D"], false, 1e-3, 1e4);
        seeds = numbers("--seeds", opt["--seeds"], true, 0, 9007199254740992.0);
        d_mm = number("--d", opt["--d"], false, 1e-3, 1e3);
        silo_mm = number("--silo-d", opt["--silo-d"], false, 1e-3, 1e5);
        discharge_s = number("--discharge-s", opt["--discharge-s"], false, 1e-3, 1e5);
        fill_s = number("--fill-s", opt["--fill-s"], false, 1e-3, 1e5);
        grains = static_cast<int>(number("--grains", opt["--grains"], true, 1, 20000000));
        repeats = static_cast<int>(number("--repeats", opt["--repeats"], true, 1, 1000));
        threads = static_cast<int>(number("--threads", opt["--threads"], true, 1, 1024));
        if (opt["--fill"] != "rain" && opt["--fill"] != "pack")
            throw BadOption(fmt::format("--fill takes rain or pack, not '{}'", opt["--fill"]));
    } catch (const BadOption& e) {
        fmt::print(stderr, "bench_liggghts: {}\n", e.what());
        return 2;
    }
    const std::string siloflux = (fs::path(argv[0]).parent_path() / "siloflux").string();
    const fs::path work = opt["--keep"].empty() ? fs::temp_directory_path() /
                                                      fmt::format("bench-liggghts-{}", getpid())
                                                : fs::path(opt["--keep"]);
    fmt::print(
        "mini-DEM vs LIGGGHTS: d = {} mm, D = {} mm, silo {} mm, {} grains, {} s of discharge, no "
        "recycling, "
        "{} thread(s), the mini-DEM's fill {}; runs interleaved\n",
        opt["--d"], opt["--D"], opt["--silo-d"], opt["--grains"], opt["--discharge-s"],
        opt["--threads"], opt["--fill"] == "pack" ? "packed as LIGGGHTS'" : "rained in");
    fmt::print("{:>5} {:>5} {:>3}  {:>14} {:>14} {:>6}  {:>8} {:>8}  {:>20} {:>20}\n", "D/d",
               "seed", "rep", "mini Mps/s", "LIGGGHTS Mps/s", "ratio", "mini MB", "LIG MB",
               "mini Q kg/s", "LIGGGHTS Q kg/s");
    std::vector<double> ratios, mem_ratios, mini_tp, lig_tp;
    int uneven = 0;  // pairs left out of the throughput medians
    std::map<double, std::vector<std::pair<Run, Run>>> by_D;
    for (int rep = 1; rep <= repeats; ++rep) {
        for (double D : Ds) {
            for (double seed : seeds) {
                pipeline::DemArgs a;
                a.d_mm = d_mm;
                a.D_mm = D;
                a.silo_d_mm = silo_mm;
                a.grains = grains;
                a.discharge_s = discharge_s;
                a.seed = static_cast<std::uint64_t>(seed);
                a.threads = threads;
                a.no_recycle = true;
                if (opt["--fill"] == "pack")
                    a.fill = sim::dem::SiloConfig::FillMode::pack, a.fall_s = fill_s;
                // Alternate which engine goes first, so that drift does not favour one.
                Run mini, lig;
                auto dir = work / fmt::format("D{}-s{}-r{}", D, seed, rep);
                if (rep % 2) {
                    mini = run_mini(siloflux, a);
                    lig = run_liggghts(siloflux, a, fill_s, dir);
                } else {
                    lig = run_liggghts(siloflux, a, fill_s, dir);
                    mini = run_mini(siloflux, a);
                }
                double tm = mini.ps / mini.wall, tl = lig.ps / lig.wall;
                // A pair where one run clogged compares different work (grains at rest are cheap).
                if (mini.cls == "steady" && lig.cls == "steady") {
                    mini_tp.push_back(tm);
                    lig_tp.push_back(tl);
                    ratios.push_back(tm / tl);
                } else {
                    ++uneven;
                }
                mem_ratios.push_back(mini.rss_mb / lig.rss_mb);
                by_D[D / a.d_mm].push_back({mini, lig});
                std::string flow;
                if (mini.cls != "steady") flow += fmt::format("  mini-DEM: {}", mini.cls);
                if (lig.cls != "steady") flow += fmt::format("  LIGGGHTS: {}", lig.cls);
                fmt::print(
                    "{:>5.1f} {:>5} {:>3}  {:>14.3f} {:>14.3f} {:>6.2f}  {:>8.1f} {:>8.1f}  "
                    "{:>9.5f} ± {:>7.5f} "
                    "{:>9.5f} ± {:>7.5f}{}\n",
                    D / a.d_mm, seed, rep, tm / 1e6, tl / 1e6, tm / tl, mini.rss_mb, lig.rss_mb,
                    mini.Q, mini.Q_se, lig.Q, lig.Q_se, flow);
                std::fflush(stdout);
            }
        }
    }
    fmt::print(
        "\nthroughput: mini-DEM {:.3f} M particle-steps/s, LIGGGHTS {:.3f} (medians); ratio {:.2f} "
        "(median of "
        "{} pairs; goal >= 2 on one core)\n",
        median(mini_tp) / 1e6, median(lig_tp) / 1e6, median(ratios), ratios.size());
    if (uneven > 0)
        fmt::print(
            "            ({} pair(s) left out of these medians: a run did not flow steadily, so "
            "the two did "
            "different work)\n",
            uneven);
    fmt::print("peak memory: mini-DEM / LIGGGHTS = {:.2f} (median; goal <= 0.5)\n",
               median(mem_ratios));
    fmt::print(
        "\nQ by D/d (mean over the steady runs of each engine, standard error of the mean):\n");
    for (const auto& entry : by_D) {
        const auto& ratio = entry.first;
        const auto& runs = entry.second;  // named references: clang 14 cannot capture a binding
        auto steady = [&](bool first) {
            std::vector<const Run*> v;
            for (const auto& p : runs)
                if ((first ? p.first : p.second).cls == "steady")
                    v.push_back(first ? &p.first : &p.second);
            return v;
        };
        const auto mini_ok = steady(true), lig_ok = steady(false);
        for (int e = 0; e < 2; ++e) {
            const std::size_t left = runs.size() - (e == 0 ? mini_ok : lig_ok).size();
            if (left == 0) continue;
            std::map<std::string, int> why;
            for (const auto& p : runs)
                if (const auto& r = e == 0 ? p.first : p.second; r.cls != "steady") ++why[r.cls];
            std::string list;
            for (const auto& w : why)
                list += fmt::format("{}{} {}", list.empty() ? "" : ", ", w.second, w.first);
            fmt::print(
                "  D/d = {:4.1f}: {} of {} {} runs did not flow steadily ({}): left out of its Q\n",
                ratio, left, runs.size(), e == 0 ? "mini-DEM" : "LIGGGHTS", list);
        }
        if (mini_ok.empty() || lig_ok.empty()) {
            fmt::print("  D/d = {:4.1f}: no Q to compare (an engine has no steady run)\n", ratio);
            continue;
        }
        auto has_q = [](const std::vector<const Run*>& v) {
            return std::all_of(v.begin(), v.end(),
                               [](const Run* r) { return std::isfinite(r->Q); });
        };
        if (!has_q(mini_ok) || !has_q(lig_ok)) {
            fmt::print(
                "  D/d = {:4.1f}: no Q to compare (a discharge too short for a window of Q: a run "
                "for the throughput alone)\n",
                ratio);
            continue;
        }
        auto stats = [&](bool first) {
            std::vector<double> q;
            for (const Run* r : first ? mini_ok : lig_ok) q.push_back(r->Q);
            double mean = 0;
            for (double x : q) mean += x;
            mean /= static_cast<double>(q.size());
            double var = 0;
            for (double x : q) var += (x - mean) * (x - mean);
            double se = q.size() > 1 ? std::sqrt(var / static_cast<double>(q.size() - 1) /
                                                 static_cast<double>(q.size()))
                                     : (first ? mini_ok : lig_ok)[0]->Q_se;
            return std::pair{mean, se};
        };
        auto [qm, sm] = stats(true);
        auto [ql, sl] = stats(false);
        double comb = std::sqrt(sm * sm + sl * sl);
        fmt::print(
            "  D/d = {:4.1f}: mini {:.5f} ± {:.5f}, LIGGGHTS {:.5f} ± {:.5f} kg/s; difference "
            "{:+.2f} % "
            "({:.1f} combined standard errors; goal: within 1 and within 5 %)\n",
            ratio, qm, sm, ql, sl, 100 * (qm / ql - 1), std::abs(qm - ql) / comb);
        const std::size_t fewest = std::min(mini_ok.size(), lig_ok.size());
        if (fewest < 3)
            fmt::print(
                "             only {} steady run(s) at this D/d: the standard errors are {}, which "
                "understates the "
                "spread between seeds; give 3 or more seeds for the comparison\n",
                fewest, fewest == 1 ? "a run's own fit's" : "from two values");
        // Where a difference comes from: Q = rho_g A <u_z phi>_A; <phi>_A is the packing's share.
        auto mean_of = [](const std::vector<const Run*>& v, double Run::*field) {
            double sum = 0;
            for (const Run* r : v) sum += r->*field;
            return sum / static_cast<double>(v.size());
        };
        double pm = mean_of(mini_ok, &Run::phi_A), pl = mean_of(lig_ok, &Run::phi_A);
        double fm = mean_of(mini_ok, &Run::uphi_A), fl = mean_of(lig_ok, &Run::uphi_A);
        fmt::print(
            "             aperture fields: <phi>_A mini {:.4f}, LIGGGHTS {:.4f} ({:+.2f} %); <u_z "
            "phi>_A mini "
            "{:.5f}, LIGGGHTS {:.5f} m/s ({:+.2f} %)\n",
            pm, pl, 100 * (pm / pl - 1), fm, fl, 100 * (fm / fl - 1));
    }
    if (opt["--keep"].empty()) fs::remove_all(work);
    return 0;
} catch (const std::exception& e) {
    // A failed run: its message, and its folder kept (a LIGGGHTS failure points at its log there).
    fmt::print(stderr, "bench_liggghts: {}\n", e.what());
    return 1;
}
