#include "pipeline/dem_runner.hpp"

#include <fmt/format.h>
#include <unistd.h>
#include <atomic>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>

#include "config.hpp"
#include "core/range.hpp"
#include "pipeline/dem_record.hpp"
#include "pipeline/errors.hpp"
#include "pipeline/packing.hpp"
#include "sim/dem/silo.hpp"
#include "sim/vtk.hpp"

namespace siloflux::pipeline {

namespace {
using clk = std::chrono::steady_clock;

// The grains' frames into a folder as the discharge goes (sim/vtk.hpp); the collection is
// rewritten after each frame, so that an interrupted run leaves a series ParaView opens.
class GrainDump {
  public:
    GrainDump(std::string dir, double hz) : dir_(std::move(dir)), every_(1.0 / hz) {
        if (dir_.empty()) return;
        std::error_code ec;
        std::filesystem::create_directories(dir_, ec);
        if (ec || !std::filesystem::is_directory(dir_))
            throw BadInput(fmt::format("--dump {}: cannot make the folder ({})", dir_,
                                       ec ? ec.message() : "not a folder"));
    }
    // A frame at `t` when the next one is due (t = 0 is the opening).
    void frame(const sim::dem::Silo& silo, double t) {
        if (dir_.empty() || t < next_ - 1e-9) return;
        write_frame(silo, t);
    }
    // The last state, at the end of the discharge (or where it was stopped), unless the last
    // frame is of it already: at --dump-hz 10 over 1 s, the last sample (t = 0.995 s) comes
    // before the frame of 1.0 s is due.
    void end(const sim::dem::Silo& silo, double t) {
        if (dir_.empty() || (!frames_.empty() && frames_.back().t_s >= t - 1e-9)) return;
        write_frame(silo, t);
    }
    int frames() const { return static_cast<int>(frames_.size()); }
    // For a checkpoint: the frames written and the time of the next; and back.
    nlohmann::json state() const {
        nlohmann::json f = nlohmann::json::array();
        for (const auto& fr : frames_) f.push_back({{"t", fr.t_s}, {"file", fr.file}});
        return {{"frames", f}, {"next", next_}};
    }
    void restore(const nlohmann::json& j) {
        frames_.clear();
        for (const auto& fr : j.at("frames"))
            frames_.push_back({fr.at("t").get<double>(), fr.at("file").get<std::string>()});
        next_ = j.at("next").get<double>();
    }

  private:
    void write_frame(const sim::dem::Silo& silo, double t) {
        next_ = (static_cast<double>(frames_.size()) + 1) * every_;
        silo.snapshot(x_, v_, r_, id_);
        if (frames_.empty()) {
            // The silo's walls, once: as high as the column at the first frame, and a grain more.
            const auto& c = silo.config();
            double top = 0;
            for (std::size_t i = 0; i < x_.size(); ++i) top = std::max(top, x_[i].z + r_[i]);
            write(dump_silo_name, [&](std::ostream& o) {
                sim::vtk::write_silo(o, 0.5 * c.silo_d_m, 0.5 * c.D_m, top + c.d_m);
            });
        }
        sim::vtk::Frame f{t, fmt::format("grains_{:06d}.vtp", frames_.size())};
        write(f.file, [&](std::ostream& o) { sim::vtk::write_polydata(o, x_, v_, r_, id_); });
        frames_.push_back(f);
        write(dump_collection_name,
              [&](std::ostream& o) { sim::vtk::write_collection(o, frames_); });
    }
    template <class F>
    void write(const std::string& name, F&& body) {
        const auto path = std::filesystem::path(dir_) / name;
        const auto tmp = std::filesystem::path(dir_) / (name + ".tmp");
        {
            std::ofstream o(tmp, std::ios::binary);
            body(o);
            o.close();
            if (!o) throw std::runtime_error(fmt::format("cannot write {}", tmp.string()));
        }
        std::filesystem::rename(tmp, path);  // whole files only
    }
    std::string dir_;
    double every_, next_ = 0;
    std::vector<sim::vtk::Frame> frames_;
    std::vector<sim::dem::Vec3> x_, v_;
    std::vector<double> r_;
    std::vector<std::int64_t> id_;
};

// A checkpoint of a run in its discharge: the first line "siloflux dem checkpoint", then a JSON
// header (the run's arguments, where the discharge is, what the run had computed that is small:
// the fill's numbers, the frames written, the slices), then bytes: the silo's state, the aperture
// fields' snapshots and M(t) so far. Written whole (write_saved) every --checkpoint-every-s.
constexpr SavedKind checkpoint_kind{"siloflux dem checkpoint", 1,       "--resume",
                                    "dem run --checkpoint",    "bytes", "crc32"};

struct RunSoFar {
    sim::dem::Silo::DischargeAt at;
    double t_open = 0, fill_kg = 0, fill_wall = 0;
    long fill_ps = 0;
    nlohmann::json dump;
    std::vector<DemSlice> slices;
    std::vector<sim::dem::OutflowSample> samples;
    double resumed_at_s = 0;  // (resumed: the discharge's time at the checkpoint)
};

nlohmann::json slice_state(const DemSlice& s) {
    return {{"name", s.name}, {"t", s.t_s}, {"x", s.x}, {"z", s.z}, {"r", s.r}, {"speed", s.speed}};
}

void write_checkpoint(const std::string& path, const DemArgs& a, sim::dem::Silo& silo,
                      const sim::dem::ApertureFields& fields, const RunSoFar& r) {
    std::ostringstream bytes;
    silo.save_state(bytes);
    fields.save(bytes);
    const auto n = static_cast<std::uint64_t>(r.samples.size());
    bytes.write(reinterpret_cast<const char*>(&n), sizeof n);
    for (const auto& s : r.samples)
        for (double v : {s.t_s, s.mass_out_kg})
            bytes.write(reinterpret_cast<const char*>(&v), sizeof v);
    const auto b = bytes.str();
    nlohmann::json slices = nlohmann::json::array();
    for (const auto& s : r.slices) slices.push_back(slice_state(s));
    const nlohmann::json header = {
        {"siloflux_version", version_string},
        {"args", a.to_json()},
        {"at", {{"step", r.at.step}, {"t0", r.at.t0}, {"m0", r.at.m0}}},
        {"t_discharge_s", silo.time() - r.at.t0},
        {"fill",
         {{"t_open", r.t_open}, {"kg", r.fill_kg}, {"wall_s", r.fill_wall}, {"ps", r.fill_ps}}},
        {"dump", r.dump},
        {"slices", slices}};
    write_saved(checkpoint_kind, path, header, b, "the checkpoint");
}

// The checkpoint's header and bytes, checked whole; BadInput naming the file otherwise.
std::pair<nlohmann::json, std::string> read_checkpoint_file(const std::string& path) {
    auto saved = read_saved(checkpoint_kind, path, {"args", "at"});
    return {std::move(saved.header), std::move(saved.bytes)};
}

RunSoFar load_checkpoint(const std::string& path, sim::dem::Silo& silo,
                         sim::dem::ApertureFields& fields) {
    auto [h, b] = read_checkpoint_file(path);
    std::istringstream in(std::move(b));  // (moved: the state's bytes held once)
    RunSoFar r;
    try {
        silo.load_state(in);
        fields.load(in);
        std::uint64_t n = 0;
        if (!in.read(reinterpret_cast<char*>(&n), sizeof n) || n > (1U << 28))
            throw std::runtime_error("its M(t) is damaged");
        for (std::uint64_t k = 0; k < n; ++k) {
            double t = 0, m = 0;
            if (!in.read(reinterpret_cast<char*>(&t), sizeof t) ||
                !in.read(reinterpret_cast<char*>(&m), sizeof m))
                throw std::runtime_error("its M(t) ends early");
            r.samples.push_back({t, m});
        }
        r.at = {h["at"].at("step").get<long>(), h["at"].at("t0").get<double>(),
                h["at"].at("m0").get<double>()};
        const auto& fill = h.at("fill");
        r.t_open = fill.at("t_open").get<double>();
        r.fill_kg = fill.at("kg").get<double>();
        r.fill_wall = fill.at("wall_s").get<double>();
        r.fill_ps = fill.at("ps").get<long>();
        r.dump = h.at("dump");
        for (const auto& s : h.at("slices"))
            r.slices.push_back(
                {s.at("name").get<std::string>(), s.at("t").get<double>(),
                 s.at("x").get<std::vector<double>>(), s.at("z").get<std::vector<double>>(),
                 s.at("r").get<std::vector<double>>(), s.at("speed").get<std::vector<double>>()});
    } catch (const std::exception& e) {
        throw BadInput(fmt::format("--resume {}: {}", path, e.what()));
    }
    return r;
}

std::string duration_text(double s) {
    if (!std::isfinite(s) || s < 0) return "?";
    if (s < 60) return fmt::format("{:.0f} s", s);
    return fmt::format("{:.0f} min {:02.0f} s", std::floor(s / 60), std::fmod(s, 60));
}
}  // namespace

void DemArgs::from_json(const nlohmann::json& j, const std::string& where) {
    if (!j.is_object()) throw BadInput(fmt::format("{}: a scenario is a JSON object", where));
    for (auto it = j.begin(); it != j.end(); ++it) {
        // Named references, not a structured binding: clang 14 cannot capture those.
        const std::string& k = it.key();
        const nlohmann::json& v = it.value();
        auto num = [&]() {
            if (!v.is_number())
                throw BadInput(
                    fmt::format("{}: '{}' must be a number, not {}", where, k, v.dump()));
            return v.get<double>();
        };
        // A count or a seed: a whole number in [lo, hi], checked before any conversion (a double
        // out of an integer's range converts to nothing defined).
        auto whole = [&](double lo, double hi) {
            const double x = num();
            if (!(x >= lo && x <= hi) || x != std::floor(x))
                throw BadInput(
                    fmt::format("{}: '{}' must be a whole number from {:.0f} to {:.0f}, not {}",
                                where, k, lo, hi, v.dump()));
            return x;
        };
        if (k == "d")
            d_mm = num();
        else if (k == "d-std")
            d_std_mm = num();
        else if (k == "rho")
            rho = num();
        else if (k == "D")
            D_mm = num();
        else if (k == "silo-d")
            silo_d_mm = num();
        else if (k == "grains")
            grains = static_cast<int>(whole(0, sim::dem::SiloConfig::max_grains));
        else if (k == "fill-kg")
            fill_kg = num();
        else if (k == "discharge-s")
            discharge_s = num();
        else if (k == "seed") {
            // An integer seed is taken exactly; a double only up to 2^53, where doubles stop being
            // whole numbers one apart.
            if (v.is_number_unsigned())
                seed = v.get<std::uint64_t>();
            else
                seed = static_cast<std::uint64_t>(whole(0, 9007199254740992.0));
        } else if (k == "threads")
            threads = static_cast<int>(whole(1, 256));
        else if (k == "rate-hz")
            rate_hz = num();
        else if (k == "snapshot-hz")
            snapshot_hz = num();
        else if (k == "dt")
            dt = num();
        else if (k == "e")
            e = num();
        else if (k == "E")
            E = num();
        else if (k == "nu")
            nu = num();
        else if (k == "mu-s")
            mu_s = num();
        else if (k == "mu-r")
            mu_r = num();
        else if (k == "fill") {
            const auto f =
                v.is_string() ? sim::dem::parse_fill_mode(v.get<std::string>()) : std::nullopt;
            if (!f)
                throw BadInput(fmt::format("{}: 'fill' must be \"rain\" or \"pack\", not {}", where,
                                           v.dump()));
            fill = *f;
        } else if (k == "fall-s")
            fall_s = num();
        else if (k == "dump") {
            if (!v.is_string() || v.get<std::string>().empty())
                throw BadInput(
                    fmt::format("{}: 'dump' must be a folder's name, not {}", where, v.dump()));
            dump_dir = v.get<std::string>();
        } else if (k == "dump-hz")
            dump_hz = num();
        else if (k == "packing") {
            if (!v.is_string() || v.get<std::string>().empty())
                throw BadInput(fmt::format("{}: 'packing' must be a packing file's name, not {}",
                                           where, v.dump()));
            packing = v.get<std::string>();
        } else if (k == "no-recycle") {
            if (!v.is_boolean())
                throw BadInput(fmt::format("{}: 'no-recycle' must be true or false", where));
            no_recycle = v.get<bool>();
        } else if (k == "balance" || k == "grain" || k == "aperture" || k == "silo" ||
                   k == "model") {
            // read by `simulate`
        } else {
            throw BadInput(fmt::format(
                "{}: unknown key '{}' (keys are the `dem run` flags without dashes)", where, k));
        }
    }
}

nlohmann::json DemArgs::to_json() const {
    nlohmann::json j = {{"d", d_mm},
                        {"d-std", d_std_mm},
                        {"rho", rho},
                        {"D", D_mm},
                        {"silo-d", silo_d_mm},
                        {"discharge-s", discharge_s},
                        {"seed", seed},
                        {"threads", threads},
                        {"rate-hz", rate_hz},
                        {"snapshot-hz", snapshot_hz},
                        {"dt", dt},
                        {"e", e},
                        {"E", E},
                        {"nu", nu},
                        {"mu-s", mu_s},
                        {"mu-r", mu_r},
                        {"no-recycle", no_recycle},
                        {"fill", sim::dem::to_string(fill)},
                        {"fall-s", fall_s}};
    if (grains) j["grains"] = *grains;
    if (fill_kg) j["fill-kg"] = *fill_kg;
    if (!dump_dir.empty()) j["dump"] = dump_dir;
    j["dump-hz"] = dump_hz;
    if (!packing.empty()) j["packing"] = packing;
    return j;
}

sim::dem::SiloConfig DemArgs::config() const {
    sim::dem::SiloConfig c;
    c.d_m = d_mm / 1000;
    c.d_std_m = d_std_mm / 1000;
    c.material.rho = rho;
    c.material.e = e;
    c.material.E = E;
    c.material.nu = nu;
    c.material.mu_s = mu_s;
    c.material.mu_r = mu_r;
    c.D_m = D_mm / 1000;
    c.silo_d_m = silo_d_mm / 1000;
    c.seed = seed;
    c.threads = threads;
    c.recycle = !no_recycle;
    c.dt = dt;
    c.fill_mode = fill;
    Range::above(0, 60, "s").require<BadInput>("--fall-s", fall_s);
    c.pack_fall_s = fall_s;
    if (grains && fill_kg) throw BadInput("give --grains or --fill-kg, not both");
    double m_grain = rho * M_PI / 6.0 * std::pow(c.d_m, 3);
    if (fill_kg) {
        if (!(*fill_kg > 0)) throw BadInput(fmt::format("--fill-kg must be > 0, not {}", *fill_kg));
        if (!(d_mm > 0 && std::isfinite(d_mm)))
            throw BadInput(fmt::format("--d must be > 0 mm, not {}", d_mm));
        constexpr double max_grains = sim::dem::SiloConfig::max_grains;
        const double n = std::round(*fill_kg / m_grain);
        if (!(n <= max_grains))
            throw BadInput(fmt::format("--fill-kg {} kg is {:.3g} grains of {} mm; at most {:.0f}",
                                       *fill_kg, n, d_mm, max_grains));
        c.grains = static_cast<int>(n);
    } else {
        c.grains = grains.value_or(2000);
    }
    if (c.grains < 10) throw BadInput(fmt::format("at least 10 grains, not {}", c.grains));
    Range::above(0, 3600, "s").require<BadInput>("--discharge-s", discharge_s);
    if (!(snapshot_hz >= 1 && snapshot_hz <= 2000))
        throw BadInput(fmt::format("--snapshot-hz must be 1 to 2000, not {}", snapshot_hz));
    if (!(rate_hz >= 100 && rate_hz <= 10000))
        throw BadInput(fmt::format("--rate-hz must be 100 to 10000, not {}", rate_hz));
    // A frame is taken at a sample of M(t): at most one a sample.
    if (!(dump_hz > 0 && dump_hz <= rate_hz))
        throw BadInput(fmt::format("--dump-hz must be above 0 and at most --rate-hz ({}), not {}",
                                   rate_hz, dump_hz));
    try {
        c.validate();
    } catch (const std::invalid_argument& ex) {
        throw BadInput(ex.what());
    }
    return c;
}

analysis::WindowConfig dem_window(double discharge_s, double rate_hz) {
    analysis::WindowConfig w;
    w.m_lo_kg = 0.5;
    w.m_hi_kg = 2.5;
    w.t_delay_s = 0.3;
    w.t_len_s = std::max(0.05, discharge_s - 0.3 - 2.0 / rate_hz);
    w.onset_skip_s = 0.3;
    return w;
}

DemSlice slice_through_axis(std::string name, double t_s, const std::vector<sim::dem::Vec3>& x,
                            const std::vector<sim::dem::Vec3>& v, const std::vector<double>& r) {
    DemSlice sl{std::move(name), t_s, {}, {}, {}, {}};
    for (std::size_t i = 0; i < x.size(); ++i)
        if (in_slice(x[i], r[i])) {
            sl.x.push_back(x[i].x);
            sl.z.push_back(x[i].z);
            sl.r.push_back(std::sqrt(r[i] * r[i] - x[i].y * x[i].y));
            sl.speed.push_back(std::sqrt(v[i].x * v[i].x + v[i].y * v[i].y + v[i].z * v[i].z));
        }
    return sl;
}

namespace {
struct DischargeStopped {};  // thrown from the discharge's callback: the run keeps its samples

// The run's parameters as run.json keeps them (c: the validated configuration, dt its step).
nlohmann::json params_json(const DemArgs& a, const sim::dem::SiloConfig& c, double dt) {
    return {{"d_mm", a.d_mm},
            {"d_std_mm", a.d_std_mm},
            {"rho", a.rho},
            {"D_mm", a.D_mm},
            {"silo_d_mm", a.silo_d_mm},
            {"grains", c.grains},
            {"discharge_s", a.discharge_s},
            {"seed", a.seed},
            {"threads", a.threads},
            {"recycle", c.recycle},
            {"fill", sim::dem::to_string(a.fill)},
            {"fall_s", a.fall_s},
            {"e", a.e},
            {"E", a.E},
            {"nu", a.nu},
            {"mu_s", a.mu_s},
            {"mu_r", a.mu_r},
            {"dt", dt},
            {"rate_hz", a.rate_hz},
            {"siloflux_version", version_string}};
}

// Each slice by its name and time, with its grains' reach: what run.json says of the pictures.
nlohmann::json slices_json(const std::vector<DemSlice>& slices) {
    nlohmann::json out = nlohmann::json::array();
    for (const auto& sl : slices) {
        double reach = 0, low = 0;
        for (std::size_t i = 0; i < sl.x.size(); ++i) {
            reach = std::max(reach, std::abs(sl.x[i]) + sl.r[i]);
            low = i ? std::min(low, sl.z[i] - sl.r[i]) : sl.z[i] - sl.r[i];
        }
        out.push_back({{"name", sl.name},
                       {"t_s", sl.t_s},
                       {"grains", sl.x.size()},
                       {"max_abs_x_plus_r_m", reach},
                       {"min_z_minus_r_m", low}});
    }
    return out;
}

// The discharge's progress bar on a terminal: t of discharge_s, M, the throughput since the
// opening (`rate`, particle-steps/s) and the time left at that pace (w: wall seconds so far).
void print_discharge_progress(double t, double discharge_s, double m, double rate, double w) {
    int filled = static_cast<int>(30 * t / discharge_s);
    fmt::print(stderr,
               "\r\033[K[{}{}] {:.2f}/{:.2f} s  M = {:.3f} kg  {:.2f} M particle-steps/s  left {}",
               std::string(static_cast<std::size_t>(filled), '#'),
               std::string(static_cast<std::size_t>(30 - filled), '.'), t, discharge_s, m,
               rate / 1e6, duration_text(w / t * (discharge_s - t)));
}

double seconds_since(clk::time_point t0) {
    return std::chrono::duration<double>(clk::now() - t0).count();
}
nlohmann::json partial_json(const DemRun& run, const DemArgs& a) {
    if (!run.stopped_at_s) return nullptr;
    return {{"stopped_at_s", *run.stopped_at_s},
            {"of_discharge_s", a.discharge_s},
            {"reason", "interrupted"}};
}
nlohmann::json dump_json(const DemArgs& a, int frames) {
    return {{"dir", a.dump_dir},
            {"frames", frames},
            {"collection", dump_collection_name},
            {"silo", dump_silo_name}};
}

// The silo at its opening: a packing opened, or filled here; or, resumed, the moment of the
// checkpoint with what the run had computed by then.
RunSoFar start_run(const DemArgs& a, const DemCheckpoints& cp, sim::dem::Silo& silo,
                   sim::dem::ApertureFields& fields, nlohmann::json& packing, bool bar,
                   const std::atomic<bool>& stop, const std::function<double()>& elapsed) {
    if (!cp.resume.empty()) return load_checkpoint(cp.resume, silo, fields);
    if (!a.packing.empty()) {
        packing = load_packing(a, a.packing, silo);
    } else {
        silo.fill([&](double t, int inserted) {
            if (stop.load()) throw std::runtime_error("interrupted while filling");
            if (bar)
                fmt::print(stderr, "\r\033[Kfill: t = {:.2f} s, {}/{} grains in, {:.0f} s", t,
                           inserted, silo.config().grains, elapsed());
        });
    }
    RunSoFar r;
    r.fill_wall = elapsed();
    for (std::size_t i = 0; i < silo.size(); ++i)
        if (silo.active(i)) r.fill_kg += silo.mass(i);
    r.fill_ps = silo.particle_steps();
    r.t_open = silo.time();
    r.samples = {{0.0, 0.0}};  // as discharge() starts
    return r;
}

}  // namespace

DemArgs checkpoint_args(const std::string& path) {
    const auto [header, bytes] = read_checkpoint_file(path);
    DemArgs a;
    a.from_json(header["args"], path);
    return a;
}

DemRun run_dem(const DemArgs& a, bool progress_bar, const std::atomic<bool>& stop,
               bool keep_partial, const DemCheckpoints& cp) {
    DemRun run;
    sim::dem::SiloConfig c = a.config();
    const double m_grain = a.rho * M_PI / 6.0 * std::pow(c.d_m, 3);
    const bool bar = progress_bar && ::isatty(STDERR_FILENO);
    const auto wall0 = clk::now();
    sim::dem::Silo silo(c);
    std::function<double()> elapsed = [&] {
        return std::chrono::duration<double>(clk::now() - wall0).count();
    };
    nlohmann::json packing;  // the packing opened, or null: filled here
    sim::dem::ApertureFields fields(c.D_m, c.d_m);
    RunSoFar so_far = start_run(a, cp, silo, fields, packing, bar, stop, elapsed);
    // The steps this process computed (a packing's or a checkpoint's were computed before).
    const long ps0 = (!packing.is_null() || !cp.resume.empty()) ? silo.particle_steps() : 0;
    const long steps0 = (!packing.is_null() || !cp.resume.empty()) ? silo.steps() : 0;
    const bool resumed = !cp.resume.empty();
    if (resumed) so_far.resumed_at_s = silo.time() - so_far.at.t0;
    run.fill_kg = so_far.fill_kg;
    const double fill_wall = so_far.fill_wall, t_open = so_far.t_open;
    const long fill_ps = so_far.fill_ps;
    std::vector<sim::dem::Vec3> sx, sv;
    std::vector<double> sr;
    auto snapshot = [&](double t) {
        silo.snapshot(sx, sv, sr, [&](sim::dem::Vec3 x, double r) { return fields.reaches(x, r); });
        fields.add_snapshot(t, sx, sv, sr);
    };
    GrainDump dump(a.dump_dir, a.dump_hz);
    auto slice = [&](const char* name, double t) {
        std::vector<sim::dem::Vec3> x, v;
        std::vector<double> r;
        silo.snapshot(x, v, r, in_slice);
        run.slices.push_back(slice_through_axis(name, t, x, v, r));
    };
    if (resumed) {
        dump.restore(so_far.dump);
        run.slices = so_far.slices;
    } else {
        dump.frame(silo, 0.0);  // the opening
        slice("opening", 0.0);
    }
    auto& computed = so_far.samples;  // M(t) so far
    auto progress = [&](double t, double m) {
        computed.push_back({t, m});
        if (stop.load()) throw DischargeStopped{};
        dump.frame(silo, t);
        if (run.slices.size() == 1 && t >= 0.5 * a.discharge_s) slice("mid", t);
        if (!bar || std::fmod(t, 0.05) > 1.0 / a.rate_hz) return;
        double w = elapsed() - fill_wall;
        double rate = static_cast<double>(silo.particle_steps() - fill_ps) / std::max(w, 1e-9);
        print_discharge_progress(t, a.discharge_s, m, rate, w);
    };
    // A checkpoint every cp.every_s of wall time, once the interval's sample and snapshot are in.
    auto last_checkpoint = clk::now();
    auto after = [&](const sim::dem::Silo::DischargeAt& at) {
        if (cp.file.empty() || seconds_since(last_checkpoint) < cp.every_s) return;
        so_far.at = at;
        so_far.dump = dump.state();
        so_far.slices = run.slices;
        write_checkpoint(cp.file, a, silo, fields, so_far);
        last_checkpoint = clk::now();
    };
    std::vector<sim::dem::Silo::Sample> samples;
    try {
        auto more = silo.discharge(a.discharge_s, a.rate_hz, progress, snapshot, a.snapshot_hz,
                                   after, resumed ? &so_far.at : nullptr);
        samples = resumed ? computed : std::move(more);
    } catch (const DischargeStopped&) {
        if (!keep_partial) throw std::runtime_error("interrupted during the discharge");
        samples = computed;
        run.stopped_at_s = samples.back().t_s;
    }
    // A run that ended has no more use for its checkpoint; one stopped keeps its last.
    if (!cp.file.empty() && !run.stopped_at_s) {
        std::error_code ec;
        std::filesystem::remove(cp.file, ec);
    }
    if (bar) fmt::print(stderr, "\n");
    const double wall = elapsed();
    slice("end", samples.empty() ? a.discharge_s : samples.back().t_s);
    dump.end(silo, samples.empty() ? a.discharge_s : samples.back().t_s);

    // Q over the steady interval (S.III): 0.5-2.5 kg discharged when the run is big enough,
    // else from 0.3 s after the opening to the end.
    std::vector<double> t, m;
    for (const auto& s : samples) t.push_back(s.t_s), m.push_back(s.mass_out_kg);
    analysis::WindowConfig w = dem_window(a.discharge_s, a.rate_hz);
    auto q = analysis::analyse_flux(
        t, m, 0.0, w, c.recycle ? std::nullopt : std::optional<double>(c.grains * m_grain));
    double ps = static_cast<double>(silo.particle_steps() - ps0);
    auto f = fields.result(q.t0_s, q.t1_s);
    nlohmann::json j =
        DemRecord::from_run(q, f, c.g, c.D_m, c.material.rho, a.D_mm / a.d_mm, silo.mass_out_kg())
            .to_json();
    j.update(nlohmann::json{
        {"grains", c.grains},
        {"grains_out", silo.grains_out()},
        {"steps", silo.steps()},
        {"dt_s", silo.dt()},
        {"fill_s_simulated", t_open},
        {"wall_s", wall},
        {"wall_fill_s", fill_wall},
        {"particle_steps", silo.particle_steps()},
        {"throughput_particle_steps_per_s", ps / std::max(wall, 1e-9)},
        {"steps_run", silo.steps() - steps0},  // this process's: a packing's came before
        {"neighbour_builds", silo.neighbour_builds()},
        {"neighbour_build_s", silo.neighbour_build_seconds()},
        {"touching_pairs_at_end", silo.touching_pairs()},
        {"threads", c.threads},
        {"seed", c.seed},
        {"params", params_json(a, c, silo.dt())},
    });
    // Where it started from: a packing, a checkpoint, or neither (filled here).
    j["packing"] = packing.is_null()
                       ? nlohmann::json(nullptr)
                       : nlohmann::json{{"file", a.packing}, {"made_with", packing["made_with"]}};
    j["resumed"] = resumed
                       ? nlohmann::json{{"checkpoint", cp.resume}, {"at_s", so_far.resumed_at_s}}
                       : nlohmann::json(nullptr);
    run.config = c;
    run.samples = std::move(samples);
    run.fields = f;
    run.q = q;
    run.window = w;
    run.dump_frames = dump.frames();
    j["slices"] = slices_json(run.slices);
    j["partial"] = partial_json(run, a);
    if (!a.dump_dir.empty()) j["dump"] = dump_json(a, dump.frames());
    run.json = std::move(j);
    return run;
}

}  // namespace siloflux::pipeline
