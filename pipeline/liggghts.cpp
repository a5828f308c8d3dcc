// liggghts export / import: the deck into its folder, a finished run into the database.
#include "pipeline/liggghts.hpp"

#include <fmt/format.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>

#include "analysis/flux_fit.hpp"
#include "core/range.hpp"
#include "daq/digest.hpp"
#include "db/catalog.hpp"
#include "db/trials.hpp"
#include "pipeline/dem_record.hpp"
#include "pipeline/errors.hpp"
#include "pipeline/json_file.hpp"
#include "pipeline/simulation.hpp"
#include "pipeline/trial_copy.hpp"
#include "sim/dem/aperture_fields.hpp"

namespace siloflux::pipeline {

namespace fs = std::filesystem;

sim::liggghts::Deck make_liggghts_deck(const DemArgs& a, double fill_s) {
    auto c = a.config();  // validated, as for `dem run`
    Range::above(0, 60, "s").require<BadInput>("--fill-s", fill_s);
    // A scenario's "dump" folder is the mini-DEM's; the deck writes its frames into its own.
    return sim::liggghts::make_deck(
        c, {fill_s, a.discharge_s, a.rate_hz, a.snapshot_hz, a.dump_dir.empty() ? 0.0 : a.dump_hz},
        a.to_json());
}

ScenarioDeck make_scenario_deck(const std::string& scenario_path, double fill_s) {
    ScenarioDeck out;
    const auto scenario = read_json_file(scenario_path, "scenario");
    out.args.from_json(scenario, scenario_path);
    out.deck = make_liggghts_deck(out.args, fill_s);
    std::string grain, aperture, silo;
    names_from_scenario(scenario, scenario_path, grain, aperture, silo);
    for (auto [key, name] : {std::pair<const char*, const std::string*>{"grain", &grain},
                             {"aperture", &aperture},
                             {"silo", &silo}})
        if (!name->empty()) out.deck.manifest["scenario"][key] = *name;
    return out;
}

void move_into_place(const std::filesystem::path& tmp, const std::filesystem::path& target) {
    if (fs::exists(target)) {
        for (const auto& e : fs::directory_iterator(tmp)) {
            fs::remove_all(target / e.path().filename());
            fs::rename(e.path(), target / e.path().filename());
        }
        fs::remove_all(tmp);
    } else {
        fs::rename(tmp, target);
    }
}

void write_deck(const sim::liggghts::Deck& deck, const std::string& dir, bool force) {
    std::error_code ec;
    if (fs::exists(dir, ec) && !fs::is_empty(dir, ec) && !force)
        throw BadInput(fmt::format("{} exists and is not empty (--force to write into it)", dir));
    // Written into a sibling folder first, then moved into place: never a half-written deck.
    fs::path target(dir), tmp = target;
    tmp += fmt::format(".siloflux-tmp-{}", ::getpid());
    fs::remove_all(tmp, ec);
    fs::create_directories(tmp, ec);
    for (const auto& f : deck.folders) fs::create_directories(tmp / f, ec);
    if (ec)
        throw std::runtime_error(fmt::format("cannot create {}: {}", tmp.string(), ec.message()));
    try {
        for (const auto& [name, text] : deck.files) {
            std::ofstream f(tmp / name);
            f << text;
            if (!f) throw std::runtime_error(fmt::format("cannot write {}", (tmp / name).string()));
        }
        std::ofstream m(tmp / sim::liggghts::manifest_name);
        m << deck.manifest.dump(2) << "\n";
        if (!m)
            throw std::runtime_error(
                fmt::format("cannot write {}", (tmp / sim::liggghts::manifest_name).string()));
        m.close();
        move_into_place(tmp, target);
    } catch (...) {
        fs::remove_all(tmp, ec);
        throw;
    }
}

namespace {

// A run's export folder as its manifest describes it: the scenario, the step and the opening.
// The manifest is a file that can be edited or damaged: each value is checked for its type and
// range before it is converted.
struct RunExport {
    fs::path dir, manifest_path;
    nlohmann::json manifest;
    DemArgs args;
    sim::dem::SiloConfig cfg;
    double dt = 0;
    long open_step = 0;

    explicit RunExport(const std::string& folder)
        : dir(folder), manifest_path(dir / sim::liggghts::manifest_name) {
        manifest = read_json_file(manifest_path.string(),
                                  "export manifest (is this a siloflux liggghts export?)");
        args.from_json(get("scenario"), manifest_path.string());
        cfg = args.config();
        const auto& dt_j = get("dt_s");
        if (!dt_j.is_number() || !(dt_j.get<double>() > 0 && dt_j.get<double>() < 1))
            throw bad_value("dt_s", "a time step in s, 0 to 1");
        dt = dt_j.get<double>();
        const auto& open_j = get("open_step");
        if (!open_j.is_number_integer() || open_j.get<long long>() < 0 ||
            open_j.get<long long>() > (1LL << 53))
            throw bad_value("open_step", "a whole number of steps, 0 to 2^53");
        open_step = static_cast<long>(open_j.get<long long>());
    }

    const nlohmann::json& get(const char* k) const {
        if (!manifest.contains(k))
            throw BadInput(fmt::format("{}: no '{}'", manifest_path.string(), k));
        return manifest[k];
    }
    BadInput bad_value(const char* k, const char* what) const {
        return BadInput(fmt::format("{}: '{}' must be {}, not {}", manifest_path.string(), k, what,
                                    get(k).dump()));
    }
    fs::path file(const char* k) const {
        if (!get(k).is_string()) throw bad_value(k, "a file name");
        return dir / get(k).get<std::string>();
    }
    // A dump's time since the opening.
    double t_of(long long step) const {
        return (static_cast<double>(step) - static_cast<double>(open_step)) * dt;
    }
    // A run cut off (a time limit, a kill) is not a whole run: its mass file stops early. What
    // is missing, or nothing.
    std::string cut_short(double t_last) const {
        const auto& every_j = manifest.contains("print_every") ? manifest["print_every"] : nullptr;
        const double print_dt = (every_j.is_number_integer() && every_j.get<long long>() > 0
                                     ? static_cast<double>(every_j.get<long long>())
                                     : 1.0) *
                                dt;
        if (t_last < args.discharge_s - 2 * print_dt - 1e-9)
            return fmt::format("the run ended at {:.2f} s of {:.2f} s", t_last, args.discharge_s);
        return {};
    }
};

// The aperture fields from the run's dumps, in the order of their names.
sim::dem::ApertureFields read_fields(const RunExport& run, int& snapshots) {
    sim::dem::ApertureFields fields(run.cfg.D_m, run.cfg.d_m);
    const fs::path dumps = run.file("dump_dir");
    std::vector<fs::path> files;
    std::error_code ec;
    if (fs::is_directory(dumps, ec))
        for (const auto& e : fs::directory_iterator(dumps)) files.push_back(e.path());
    std::sort(files.begin(), files.end());
    for (const auto& p : files) {
        auto s = sim::liggghts::read_dump(p);
        fields.add_snapshot(run.t_of(s.step), s.x, s.v, s.r);
        ++snapshots;
    }
    return fields;
}

// The slices for the pictures (a deck exported before siloflux wrote them has none). A slice
// that cannot be read costs the trial nothing: it is said in `error`, with no pictures.
DemRun read_slices(const RunExport& run, std::string& error) {
    DemRun sliced;
    sliced.config = run.cfg;
    const auto& m = run.manifest;
    if (!m.contains("slices_dir") || !m["slices_dir"].is_string()) return sliced;
    std::error_code ec;
    try {
        for (const char* name : sim::liggghts::slice_names) {
            const auto p =
                run.dir / m["slices_dir"].get<std::string>() / fmt::format("slice_{}.txt", name);
            if (!fs::exists(p, ec))
                throw sim::liggghts::BadFile(
                    fmt::format("no {}: the deck writes it (write_dump); did LIGGGHTS stop early?",
                                p.string()));
            auto s = sim::liggghts::read_dump(p);
            sliced.slices.push_back(slice_through_axis(name, run.t_of(s.step), s.x, s.v, s.r));
        }
    } catch (const sim::liggghts::BadFile& e) {
        sliced.slices.clear();
        error = e.what();
    }
    return sliced;
}

// The rest of the trial's start document, after its catalog entries: source liggghts, its
// scenario with its own window, and a copy's marks when the same files were imported before
// (and `x.again` allows it).
void liggghts_start(db::Database& d, const RunExport& run, const LiggghtsImport& x,
                    const analysis::WindowConfig& w, const std::string& digest, double m_open,
                    db::TrialStart& s) {
    if (const auto earlier = db::trials_with_digest(d, digest); !earlier.empty()) {
        if (!x.again)
            throw BadInput(fmt::format(
                "{} is already imported as trial {} (the same manifest and mass file): nothing "
                "added; --again stores it again, marked as a copy",
                run.dir.string(), earlier.front()));
        const auto first = db::find_trial(d, std::to_string(earlier.front()));
        mark_copy(d, s, db::CopyKind::import, {first.uid, first.copy_of_uid, first.time_scale});
    }
    s.source_digest = digest;
    s.source = db::TrialSource::liggghts;
    s.seed = static_cast<std::int64_t>(run.args.seed);
    auto scenario = run.get("scenario");
    if (scenario.is_object()) {
        scenario["analysis_window"] = window_json(w);  // its own window
        for (const auto& [k, v] : x.extra_scenario.items()) scenario[k] = v;
    }
    s.scenario_json = scenario.dump();
    s.command = x.command;
    const std::string from = fs::absolute(run.dir).string();
    s.notes = fmt::format("LIGGGHTS run imported from {}", from);
    s.settings_json = nlohmann::json{{"imported_from", from}, {"format", "liggghts"}}.dump();
    s.fill_kg = m_open;
}

// M_out(t) in grams as samples, its events and stop, the pictures and the engine's record, in
// one go: a failure removes the trial again. Returns its id.
std::int64_t write_liggghts_trial(db::Database& d, const db::TrialStart& s,
                                  const sim::liggghts::MassSeries& mass, const std::string& cut,
                                  const DemRun& sliced, const PictureMaker& pictures,
                                  const nlohmann::json& scenario, const nlohmann::json& dem,
                                  StoredPictures& stored) {
    const std::vector<double>&t = mass.t_s, &m = mass.m_out_kg;
    std::int64_t id = 0;
    try {
        db::TrialWriter wr(d, s, std::chrono::hours(24));
        id = wr.id();
        const double wall0 = db::unix_now_s();
        for (std::size_t i = 0; i < t.size(); ++i)
            wr.add_sample({static_cast<std::int64_t>(i), t[i] - t.front(), wall0 + t[i] - t.front(),
                           m[i] * 1000.0, "g", true, mass.raw[i]});
        wr.add_event(0.0, "aperture_opened", "the deck's opening step");
        if (!mass.torn_last_line.empty())
            wr.add_event(t.back() - t.front(), "torn_line",
                         fmt::format("the mass file's last line was cut while being written "
                                     "('{}'): left out",
                                     mass.torn_last_line.substr(0, 80)));
        wr.finish({cut.empty() ? db::TrialStatus::complete : db::TrialStatus::interrupted,
                   cut.empty() ? "imported from LIGGGHTS" : cut + "; imported with --partial",
                   static_cast<std::int64_t>(t.size()), 0});
        // Before the engine's record, which marks a campaign's case imported: an import cut
        // off in between imports the case again, pictures and all.
        stored = store_run_pictures(d, id, sliced, pictures);
        store_dem_record(d, id, scenario, dem);
    } catch (...) {
        discard_trial(d, id);
        throw;
    }
    return id;
}

}  // namespace

ImportedRun import_liggghts_run(const LiggghtsImport& x) {
    const RunExport run(x.dir);
    const auto& a = run.args;
    const auto& cfg = run.cfg;
    // M(t): the mass in the silo, printed by the deck after the opening; M_out = M(open) - M(t).
    const auto mass = sim::liggghts::read_mass_file(run.file("mass_file"), run.open_step, run.dt);
    const std::vector<double>&t = mass.t_s, &m = mass.m_out_kg;
    int snapshots = 0;
    const auto fields = read_fields(run, snapshots);
    std::string pictures_error;
    const DemRun sliced = read_slices(run, pictures_error);

    // The DEM's own Q over its steady interval, as for the mini-DEM.
    auto w = dem_window(a.discharge_s, a.rate_hz);
    auto q = analysis::analyse_flux(t, m, 0.0, w, std::optional<double>(mass.m_open_kg));
    auto f = fields.result(q.t0_s, q.t1_s);
    nlohmann::json dem =
        DemRecord::from_run(q, f, cfg.g, cfg.D_m, cfg.material.rho, a.D_mm / a.d_mm, m.back())
            .to_json();
    dem["engine"] = "liggghts";
    dem["mass_in_silo_at_opening_kg"] = mass.m_open_kg;
    dem["manifest"] = run.manifest;

    const std::string cut = run.cut_short(t.back());
    if (!cut.empty() && !x.partial)
        throw BadInput(fmt::format(
            "{}: {} (its mass file stops there: a run cut off by a time limit or a kill); "
            "--partial stores what it has as an interrupted trial",
            run.dir.string(), cut));
    const std::string digest =
        daq::sha256_of_files({run.manifest_path.string(), run.file("mass_file").string()});

    db::TrialStart s;
    // The deck's own catalog names (its scenario's), where the command line gave none.
    auto grain = x.grain, aperture = x.aperture, silo = x.silo;
    names_from_scenario(run.get("scenario"), run.manifest_path.string(), grain, aperture, silo);
    resolve_run_catalog(x.db, a, grain, aperture, silo, s);  // before anything is written
    db::Database d(x.db, db::OpenMode::create, db::Durability::normal);
    liggghts_start(d, run, x, w, digest, mass.m_open_kg, s);
    StoredPictures stored;
    const std::int64_t id =
        write_liggghts_trial(d, s, mass, cut, sliced, x.pictures, run.get("scenario"), dem, stored);
    auto an = analyse_trial(d, std::to_string(id), w);
    store_analysis(d, an);
    ImportedRun out;
    out.trial_id = id;
    out.samples = t.size();
    out.snapshots = snapshots;
    out.duration_s = t.back() - t.front();
    out.dem = std::move(dem);
    out.analysis = std::move(an);
    out.phi_A = f.phi_A;
    out.flux_from_fields_kg_s = f.flux_kg_s(cfg.material.rho);
    out.pictures = std::move(stored.names);
    // A slice that could not be read, or the drawing or storing that failed.
    out.pictures_error = pictures_error.empty() ? std::move(stored.error) : pictures_error;
    return out;
}

}  // namespace siloflux::pipeline
