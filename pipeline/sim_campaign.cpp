#include "pipeline/sim_campaign.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>

#include "db/catalog.hpp"
#include "pipeline/errors.hpp"
#include "pipeline/json_file.hpp"
#include "pipeline/packing.hpp"

namespace siloflux::pipeline {

namespace {

std::string aperture_name(double D) { return fmt::format("sim-D{:g}", D); }
std::string silo_name(double silo_d) { return fmt::format("sim-silo-{:g}", silo_d); }

double base_silo_d(const SimCampaign& c) {
    DemArgs a;
    a.from_json(c.base, c.name);
    return a.silo_d_mm;
}

SimulateArgs args_for(const SimCampaign& c, const CampaignCase& k, const std::string& db,
                      Transport transport, bool with_catalog) {
    SimulateArgs a;
    a.dem = case_dem_args(c, k);
    // The cases run side by side: each dumps its frames into a folder of its own.
    if (!a.dem.dump_dir.empty()) a.dem.dump_dir += "/" + k.key;
    if (c.base.contains("balance")) a.balance_from_json(c.base["balance"], c.name);
    a.db = db;
    a.transport = transport;
    a.quiet = true;
    if (with_catalog) {
        auto names = case_catalog(c, k);
        a.grain = names.grain;
        a.aperture = names.aperture;
        a.silo = names.silo;
    }
    a.extra_scenario = case_scenario_keys(c, k);
    return a;
}

// A case's checkpoint: DB.checkpoints/<campaign>-<case>.checkpoint, written every
// checkpoint-every-s; one there already (the case was cut off) is resumed, if it is of this run.
DemCheckpoints case_checkpoints(const SimCampaign& c, const CampaignCase& k, const std::string& db,
                                const DemArgs& args) {
    namespace fs = std::filesystem;
    const fs::path dir = db + ".checkpoints";
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec)
        throw BadInput(fmt::format("cannot make {} for the cases' checkpoints: {}", dir.string(),
                                   ec.message()));
    std::string name = c.name + "-" + k.key;
    for (auto& ch : name)
        if (!(std::isalnum(static_cast<unsigned char>(ch)) || ch == '.' || ch == '-' || ch == '_'))
            ch = '_';
    DemCheckpoints cp;
    cp.file = (dir / (name + ".checkpoint")).string();
    cp.every_s = c.checkpoint_every_s;
    if (fs::exists(cp.file, ec)) {
        auto saved = checkpoint_args(cp.file).to_json(), now = args.to_json();
        saved.erase("threads"), now.erase("threads");  // (the threads change no result)
        if (saved != now)
            throw BadInput(fmt::format(
                "case {}: its checkpoint {} is of another run (the campaign was changed since "
                "it was cut off): remove the file to run the case from its start",
                k.key, cp.file));
        cp.resume = cp.file;
    }
    return cp;
}

}  // namespace

const std::vector<double>& apertures_of(const SimCampaign& c, const CampaignGrain& g) {
    return g.apertures_mm.empty() ? c.apertures_mm : g.apertures_mm;
}

std::vector<CampaignCase> campaign_cases(const SimCampaign& c) {
    std::vector<CampaignCase> out;
    std::uint64_t k = 0, gi = 0;
    for (const auto& g : c.grains) {
        for (double D : apertures_of(c, g))
            for (int r = 1; r <= c.repeats; ++r) {
                CampaignCase cc{
                    fmt::format("{}-D{:g}-r{}", g.name, D, r), &g, D, r, c.seed + k++, ""};
                if (!c.packings.empty()) {
                    // One fill per grain and repeat: its seed, the same for every aperture.
                    cc.seed = c.seed + gi * static_cast<std::uint64_t>(c.repeats) +
                              static_cast<std::uint64_t>(r - 1);
                    cc.packing =
                        (std::filesystem::path(c.packings) / fmt::format("{}-r{}.pack", g.name, r))
                            .string();
                }
                out.push_back(std::move(cc));
            }
        ++gi;
    }
    return out;
}

DemArgs case_dem_args(const SimCampaign& c, const CampaignCase& k) {
    DemArgs a;
    a.from_json(c.base, c.name);
    a.d_mm = k.grain->d_mm;
    a.d_std_mm = k.grain->d_std_mm;
    a.rho = k.grain->rho;
    a.D_mm = k.D_mm;
    a.seed = k.seed;
    a.packing = k.packing;
    return a;
}

CaseCatalog case_catalog(const SimCampaign& c, const CampaignCase& k) {
    return {k.grain->name, aperture_name(k.D_mm), silo_name(base_silo_d(c))};
}

nlohmann::json case_scenario_keys(const SimCampaign& c, const CampaignCase& k) {
    return {{"campaign", c.name}, {"case", k.key}};
}

void ensure_campaign_catalog(db::Database& d, const SimCampaign& c) {
    // Atomic registrations: two campaigns started together on one database both find them.
    for (const auto& g : c.grains) {
        auto have =
            db::ensure_grain(d, {0, g.name, "DEM (simulated)", g.d_mm, g.d_std_mm, g.rho, {}});
        if (std::abs(have.d_mm - g.d_mm) > 1e-9)
            throw BadInput(fmt::format(
                "{}: grain {} is in the catalog with d = {} mm, the campaign says {} mm", c.name,
                g.name, have.d_mm, g.d_mm));
    }
    for (const auto& g : c.grains)
        for (double D : apertures_of(c, g))
            db::ensure_aperture(d, {0, aperture_name(D), "DEM (simulated)", D, std::nullopt});
    double sd = base_silo_d(c);
    db::ensure_silo(d, {0, silo_name(sd), "DEM (simulated)", sd});
}

std::optional<std::int64_t> campaign_case_done(db::Database& d, db::TrialSource source,
                                               const std::string& campaign,
                                               const std::string& key) {
    const auto [done, partial] = db::campaign_case_trials(d, source, campaign, key);
    for (auto id : partial)
        db::exclude_trial(d, id,
                          fmt::format("campaign {}: case {} was recorded again", campaign, key));
    return done;
}

SimCampaign SimCampaign::parse(const nlohmann::json& j, const std::string& where) {
    if (!j.is_object()) throw BadInput(fmt::format("{}: a campaign is a JSON object", where));
    SimCampaign c;
    c.source = j;
    for (const auto& [k, v] : j.items()) {
        if (k == "name") {
            if (!v.is_string() || v.get<std::string>().empty())
                throw BadInput(fmt::format("{}: 'name' must be a non-empty string", where));
            c.name = v.get<std::string>();
        } else if (k == "base") {
            if (!v.is_object())
                throw BadInput(
                    fmt::format("{}: 'base' must be an object of `dem run` keys", where));
            for (const char* own : {"d", "d-std", "rho", "D", "seed", "packing"})
                if (v.contains(own))
                    throw BadInput(fmt::format(
                        "{}: base.{} is set per case by the campaign; remove it", where, own));
            c.base = v;
        } else if (k == "grains") {
            if (!v.is_array() || v.empty())
                throw BadInput(fmt::format("{}: 'grains' must be a non-empty array", where));
            for (const auto& g : v) {
                if (!g.is_object() || !g.contains("name") || !g["name"].is_string() ||
                    !g.contains("d") || !g["d"].is_number())
                    throw BadInput(
                        fmt::format("{}: each grain needs a \"name\" and a \"d\" in mm, not {}",
                                    where, g.dump()));
                CampaignGrain cg;
                cg.name = g["name"].get<std::string>();
                cg.d_mm = g["d"].get<double>();
                for (const auto& [gk, gv] : g.items()) {
                    if (gk == "name" || gk == "d") continue;
                    if (gk == "apertures") {
                        if (!gv.is_array() || gv.empty())
                            throw BadInput(fmt::format(
                                "{}: grain {}: 'apertures' must be a non-empty array of D in mm",
                                where, cg.name));
                        for (const auto& D : gv) {
                            if (!D.is_number() || !(D.get<double>() > 0))
                                throw BadInput(fmt::format(
                                    "{}: grain {}: an aperture is a diameter in mm > 0, not {}",
                                    where, cg.name, D.dump()));
                            cg.apertures_mm.push_back(D.get<double>());
                        }
                        continue;
                    }
                    if ((gk != "d-std" && gk != "rho") || !gv.is_number())
                        throw BadInput(
                            fmt::format("{}: grain {}: '{}' is not a grain key (name, d, d-std, "
                                        "rho, apertures) or not a number",
                                        where, cg.name, gk));
                    (gk == "rho" ? cg.rho : cg.d_std_mm) = gv.get<double>();
                }
                if (!(cg.d_mm > 0))
                    throw BadInput(fmt::format("{}: grain {}: d must be > 0 mm, not {}", where,
                                               cg.name, cg.d_mm));
                for (const auto& o : c.grains)
                    if (o.name == cg.name)
                        throw BadInput(fmt::format("{}: grain {} is listed twice", where, cg.name));
                c.grains.push_back(cg);
            }
        } else if (k == "apertures") {
            if (!v.is_array() || v.empty())
                throw BadInput(
                    fmt::format("{}: 'apertures' must be a non-empty array of D in mm", where));
            for (const auto& D : v) {
                if (!D.is_number() || !(D.get<double>() > 0))
                    throw BadInput(fmt::format("{}: an aperture is a diameter in mm > 0, not {}",
                                               where, D.dump()));
                c.apertures_mm.push_back(D.get<double>());
            }
        } else if (k == "repeats") {
            // Compared as the JSON's own 64-bit integer: 4294967297 must not pass as 1.
            if (!v.is_number_integer() || v.get<long long>() < 1 || v.get<long long>() > 1000)
                throw BadInput(fmt::format("{}: 'repeats' must be a whole number 1 to 1000, not {}",
                                           where, v.dump()));
            c.repeats = static_cast<int>(v.get<long long>());
        } else if (k == "seed") {
            // Any whole number >= 0, up to 2^64 - 1 (parsed, those are unsigned; built in code,
            // signed).
            if (!(v.is_number_unsigned() || (v.is_number_integer() && v.get<long long>() >= 0)))
                throw BadInput(
                    fmt::format("{}: 'seed' must be a whole number >= 0, not {}", where, v.dump()));
            c.seed = v.get<std::uint64_t>();
        } else if (k == "packings") {
            if (!v.is_string() || v.get<std::string>().empty())
                throw BadInput(fmt::format(
                    "{}: 'packings' must be the name of a folder for the packings, not {}", where,
                    v.dump()));
            c.packings = v.get<std::string>();
        } else if (k == "checkpoint-every-s") {
            if (!v.is_number() || !(v.get<double>() > 0))
                throw BadInput(fmt::format(
                    "{}: 'checkpoint-every-s' must be a number of seconds above 0, not {}", where,
                    v.dump()));
            c.checkpoint_every_s = v.get<double>();
        } else if (k == "transport") {
            const auto t = v.is_string() ? parse_transport(v.get<std::string>()) : std::nullopt;
            if (!t)
                throw BadInput(fmt::format("{}: 'transport' must be \"pty\" or \"memory\", not {}",
                                           where, v.dump()));
            c.transport = *t;
        } else {
            throw BadInput(fmt::format(
                "{}: unknown key '{}' (name, base, grains, apertures, repeats, seed, transport, "
                "packings, checkpoint-every-s)",
                where, k));
        }
    }
    if (c.name.empty()) throw BadInput(fmt::format("{}: the campaign needs a \"name\"", where));
    if (c.grains.empty()) throw BadInput(fmt::format("{}: the campaign needs \"grains\"", where));
    for (const auto& g : c.grains)
        if (c.apertures_mm.empty() && g.apertures_mm.empty())
            throw BadInput(fmt::format("{}: the campaign needs \"apertures\" (or grain {} its own)",
                                       where, g.name));
    // The base must read as `dem run` keys (a typo is named here, not after an hour of DEM).
    DemArgs probe;
    probe.from_json(c.base, where + ": base");
    if (c.base.contains("balance"))
        SimulateArgs{}.balance_from_json(c.base["balance"], where + ": base");
    return c;
}

SimCampaign SimCampaign::read(const std::string& path) {
    return parse(read_json_file(path, "campaign file"), path);
}

namespace {

// An exclusive lock (flock) on a folder, held while it lives, waited for: no file of its own.
class FolderLock {
  public:
    explicit FolderLock(const std::string& path)
        : fd_(::open(path.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC)) {
        if (fd_ < 0)
            throw std::runtime_error(fmt::format("cannot open the folder {} to lock it: {}", path,
                                                 std::strerror(errno)));
        while (::flock(fd_, LOCK_EX) != 0)
            if (errno != EINTR) {
                const int e = errno;
                ::close(fd_);
                throw std::runtime_error(fmt::format("cannot lock {}: {}", path, std::strerror(e)));
            }
    }
    ~FolderLock() { ::close(fd_); }  // (closing releases the lock)
    FolderLock(const FolderLock&) = delete;
    FolderLock& operator=(const FolderLock&) = delete;

  private:
    int fd_;
};

}  // namespace

std::vector<CampaignOutcome> run_sim_campaign(const SimCampaign& c, const CampaignRunOptions& o) {
    const Transport transport = o.transport.value_or(c.transport);
    auto cases = campaign_cases(c);
    if (!o.only_case.empty()) {
        auto it = std::find_if(cases.begin(), cases.end(),
                               [&](const CampaignCase& k) { return k.key == o.only_case; });
        if (it == cases.end())
            throw BadInput(fmt::format("{}: no case {} (its {} cases run from {} to {})", c.name,
                                       o.only_case, cases.size(),
                                       cases.empty() ? "-" : cases.front().key,
                                       cases.empty() ? "-" : cases.back().key));
        cases = {*it};
    }
    if (o.threads < 0) throw BadInput(fmt::format("threads must be >= 1, not {}", o.threads));
    // 1. Every case checked before anything is written or run.
    for (const auto& k : cases) {
        try {
            prepare_simulated_trial(args_for(c, k, o.db, transport, false));
        } catch (const BadInput& e) {
            throw BadInput(fmt::format("{}: case {}: {}", c.name, k.key, e.what()));
        }
    }
    // 2. The catalog, and what is done already.
    std::vector<CampaignOutcome> out;
    std::vector<CampaignCase> todo;
    {
        db::Database d(o.db, db::OpenMode::create);
        ensure_campaign_catalog(d, c);
        for (const auto& k : cases) {
            if (auto id = campaign_case_done(d, db::TrialSource::simulation, c.name, k.key)) {
                CampaignOutcome oc{
                    k, CaseState::done_before, fmt::format("trial {}", *id), {{"trial_id", *id}}};
                if (o.on_case) o.on_case(oc);
                out.push_back(std::move(oc));
            } else {
                todo.push_back(k);
            }
        }
    }
    // 3. The rest, `jobs` at a time. The DEM runs in parallel; recordings take turns. A case
    // that opens a packing not made yet makes it first (one at a time: the cases of a grain
    // wait for its packing). Each case writes its checkpoint into DB.checkpoints/; a case cut
    // off before resumes from its own.
    const int cores = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
    const int jobs =
        std::clamp(o.jobs > 0 ? o.jobs : cores, 1, std::max<int>(1, static_cast<int>(todo.size())));
    static const std::atomic<bool> never{false};
    const std::atomic<bool>& stop = o.interrupt ? *o.interrupt : never;
    std::mutex record_mutex, out_mutex, packing_mutex;
    std::atomic<std::size_t> next{0};
    auto worker = [&] {
        for (;;) {
            std::size_t i = next.fetch_add(1);
            if (i >= todo.size() || stop.load()) return;
            const auto& k = todo[i];
            CampaignOutcome oc{k, CaseState::failed, "", nullptr};
            try {
                auto args = args_for(c, k, o.db, transport, true);
                args.command = o.command;
                args.interrupt_reason = o.interrupt_reason;
                if (o.threads > 0)
                    args.dem.threads = o.threads;
                else if (!c.base.contains("threads"))
                    args.dem.threads = std::max(1, cores / jobs);
                if (!k.packing.empty()) {
                    // One maker of a packing at a time, in this process and in others (the
                    // tasks of a Slurm array share the folder, which is locked): the others
                    // wait, then open it.
                    std::lock_guard lock(packing_mutex);
                    std::error_code ec;
                    auto folder = std::filesystem::path(k.packing).parent_path();
                    if (folder.empty()) folder = ".";
                    std::filesystem::create_directories(folder, ec);
                    FolderLock folder_lock(folder.string());
                    if (!std::filesystem::exists(k.packing, ec)) {
                        auto pa = args.dem;
                        pa.packing.clear();
                        save_packing(pa, k.packing, false);
                        if (o.on_packing) o.on_packing(k.packing);
                    }
                }
                auto prepared = prepare_simulated_trial(args);
                const auto cp = case_checkpoints(c, k, o.db, args.dem);
                auto run = run_dem(args.dem, false, stop, false, cp);
                std::lock_guard lock(record_mutex);
                oc.result = record_simulated_trial(prepared, run, stop, o.pictures);
                oc.result["resumed"] = run.json["resumed"];
                if (oc.result["status"] != db::to_string(db::TrialStatus::complete)) {
                    oc.message =
                        fmt::format("trial {} ended {}: {}", oc.result["trial_id"].get<long>(),
                                    oc.result["status"].get<std::string>(),
                                    oc.result["reason"].get<std::string>());
                } else if (!oc.result["ok"].get<bool>()) {
                    oc.message =
                        fmt::format("trial {}: no flux found", oc.result["trial_id"].get<long>());
                    oc.state = CaseState::recorded;
                } else {
                    oc.state = CaseState::recorded;
                    oc.message = fmt::format("trial {}", oc.result["trial_id"].get<long>());
                }
            } catch (const std::exception& e) {
                oc.message = e.what();
            }
            std::lock_guard lock(out_mutex);
            if (o.on_case) o.on_case(oc);
            out.push_back(std::move(oc));
        }
    };
    std::vector<std::thread> pool;
    for (int j = 0; j < jobs; ++j) pool.emplace_back(worker);
    for (auto& t : pool) t.join();
    return out;
}

}  // namespace siloflux::pipeline
