// The dashboard's API (docs/dashboard.md).
#include "serve/api.hpp"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include <unistd.h>

#include "db/analyses.hpp"
#include "db/database.hpp"
#include "db/pictures.hpp"
#include "db/trials.hpp"
#include "pipeline/campaign_analysis.hpp"
#include "pipeline/errors.hpp"
#include "pipeline/filter_args.hpp"
#include "pipeline/open_for_reading.hpp"
#include "pipeline/trial_analysis.hpp"
#include "pipeline/trial_json.hpp"
#include "serve/http_server.hpp"

namespace siloflux::serve {

Assets::Assets(const std::filesystem::path& dir) {
    std::error_code ec;
    if (!std::filesystem::is_directory(dir, ec) || !std::filesystem::exists(dir / "index.html", ec))
        throw NoAssets("no dashboard files in " + dir.string() +
                       " (index.html missing): run scripts/setup.sh and build, or give "
                       "--assets DIR");
    for (auto it = std::filesystem::recursive_directory_iterator(dir, ec);
         it != std::filesystem::recursive_directory_iterator(); it.increment(ec)) {
        if (ec) break;
        if (!it->is_regular_file()) continue;
        auto rel = std::filesystem::relative(it->path(), dir).generic_string();
        std::ifstream f(it->path(), std::ios::binary);
        std::ostringstream s;
        s << f.rdbuf();
        files_["/" + rel] = s.str();
    }
    dir_ = dir.string();
}

const std::string* Assets::find(const std::string& path) const {
    auto it = files_.find(path == "/" ? "/index.html" : path);
    return it == files_.end() ? nullptr : &it->second;
}

std::string Assets::content_type(const std::string& path) {
    static const std::map<std::string, std::string> types = {
        {".html", "text/html; charset=utf-8"},
        {".js", "text/javascript; charset=utf-8"},
        {".mjs", "text/javascript; charset=utf-8"},
        {".css", "text/css; charset=utf-8"},
        {".svg", "image/svg+xml"},
        {".png", "image/png"},
        {".json", "application/json"},
        {".ico", "image/x-icon"},
        {".txt", "text/plain; charset=utf-8"}};
    auto ext = std::filesystem::path(path == "/" ? "/index.html" : path).extension().string();
    auto it = types.find(ext);
    return it == types.end() ? "application/octet-stream" : it->second;
}

namespace {

namespace fs = std::filesystem;
using http::error_response;
using http::json_response;
using http::Reply;
using http::Request;
using http::Response;
using json = nlohmann::json;

// A bad request parameter: answered 400 with the message, as every InputError.
struct BadParam : InputError {
    using InputError::InputError;
};

json num(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

// ---- request parameters -----------------------------------------------------------------------

void check_known(const Request& r, const std::vector<const char*>& known) {
    for (const auto& kv : r.query) {
        const std::string& k = kv.first;  // a named reference: clang 14 cannot capture a binding
        if (std::none_of(known.begin(), known.end(), [&](const char* n) { return k == n; })) {
            std::string list;
            for (const char* n : known) list += fmt::format("{}{}", list.empty() ? "" : ", ", n);
            throw BadParam(fmt::format("unknown parameter '{}' (this address takes: {})", k,
                                       list.empty() ? "none" : list));
        }
    }
}

std::optional<double> number_param(const Request& r, const char* name) {
    auto it = r.query.find(name);
    if (it == r.query.end() || it->second.empty()) return std::nullopt;
    double v = 0;
    const auto& s = it->second;
    auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (ec != std::errc{} || p != s.data() + s.size() || !std::isfinite(v))
        throw BadParam(fmt::format("{} must be a number, not '{}'", name, s));
    return v;
}

std::optional<std::string> text_param(const Request& r, const char* name) {
    auto it = r.query.find(name);
    if (it == r.query.end() || it->second.empty()) return std::nullopt;
    return it->second;
}

// A whole number from lo to hi (none: no upper bound), or BadParam stating that range.
std::int64_t whole(const std::string& s, const char* what, std::int64_t lo = 0,
                   std::optional<std::int64_t> hi = std::nullopt) {
    std::int64_t v = 0;
    auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (s.empty() || ec != std::errc{} || p != s.data() + s.size() || v < lo || (hi && v > *hi))
        throw BadParam(
            fmt::format("{} must be a whole number {}, not '{}'", what,
                        hi ? fmt::format("from {} to {}", lo, *hi) : fmt::format("≥ {}", lo), s));
    return v;
}

constexpr std::initializer_list<const char*> filter_params = {
    "grain",     "d",     "D",     "D_min",  "D_max",  "ratio_min",
    "ratio_max", "since", "until", "status", "source", "excluded"};

// The same filters as `trials list` (the query's names are the flags' without dashes).
pipeline::FilterArgs filter_from(const Request& r) {
    pipeline::FilterArgs f;
    f.grain = text_param(r, "grain");
    f.d = number_param(r, "d");
    f.D = number_param(r, "D");
    f.D_min = number_param(r, "D_min");
    f.D_max = number_param(r, "D_max");
    f.ratio_min = number_param(r, "ratio_min");
    f.ratio_max = number_param(r, "ratio_max");
    f.since = text_param(r, "since");
    f.until = text_param(r, "until");
    f.status = text_param(r, "status");
    f.source = text_param(r, "source");
    if (auto e = text_param(r, "excluded")) {
        if (*e != "0" && *e != "1")
            throw BadParam(fmt::format("excluded must be 0 or 1, not '{}'", *e));
        f.excluded = *e == "1";
    }
    return f;
}

// window_kg and time_window: a window for every trial, or (neither given) each trial's own.
std::optional<analysis::WindowConfig> window_from(const Request& r) {
    return pipeline::window_from(text_param(r, "window_kg"), text_param(r, "time_window"),
                                 pipeline::ParamNames::query);
}

// ---- the API ----------------------------------------------------------------------------------

class Api : public http::Handler {
  public:
    Api(std::string db_path, const Assets& assets, std::chrono::milliseconds poll)
        : db_path_(std::move(db_path)), assets_(assets), poll_(poll) {}

    Reply handle(const Request& r) override {
        try {
            if (r.path.rfind("/api/", 0) == 0 || r.path == "/api") return api(r);
            if (const auto* body = assets_.find(r.path)) {
                Response res{200, Assets::content_type(r.path), *body, "no-cache"};
                return res;
            }
            return Response{404, "text/plain; charset=utf-8",
                            fmt::format("nothing at {}\n", r.path)};
        } catch (const NotFound& e) {
            return error_response(404, e.what());
        } catch (const InputError& e) {
            return error_response(400, e.what());
        }
    }

  private:
    db::Database& database() {
        if (!db_) db_ = std::make_unique<db::Database>(db_path_, db::OpenMode::read_only);
        return *db_;
    }

    Reply api(const Request& r) {
        std::vector<std::string> parts;
        std::stringstream ss(r.path.substr(5));
        for (std::string p; std::getline(ss, p, '/');)
            if (!p.empty()) parts.push_back(p);
        if (parts.size() == 1 && parts[0] == "trials") return trials(r);
        if (parts.size() == 1 && parts[0] == "campaign") return campaign(r);
        if (parts.size() == 1 && parts[0] == "status") return status(r);
        if (parts.size() >= 2 && parts[0] == "trials") {
            // The id or the uid, as everywhere (docs/database.md).
            const auto id = db::find_trial(database(), parts[1]).id;
            if (parts.size() == 2) return trial(r, id);
            if (parts.size() == 3 && parts[2] == "samples") return samples(r, id);
            if (parts.size() == 3 && parts[2] == "analyses") return analyses(r, id);
            if (parts.size() == 3 && parts[2] == "live") return live(r, id);
            if (parts.size() == 4 && parts[2] == "pictures") return picture(r, id, parts[3]);
        }
        return error_response(404, fmt::format("no API at {} (see docs/dashboard.md)", r.path));
    }

    db::TrialSummary summary(std::int64_t id) {
        return db::find_trial(database(), std::to_string(id));
    }

    Reply status(const Request& r) {
        check_known(r, {});
        auto& d = database();
        return json_response(200, json{{"db", d.path()},
                                       {"schema_version", d.schema_version()},
                                       {"read_only", true},
                                       {"assets", assets_.dir()}}
                                      .dump());
    }

    Reply trials(const Request& r) {
        check_known(r, filter_params);
        auto f = filter_from(r).filter(pipeline::ParamNames::query);
        json out = json::array();
        for (const auto& t : db::list_trials(database(), f)) out.push_back(pipeline::trial_json(t));
        return json_response(200, out.dump());
    }

    Reply trial(const Request& r, std::int64_t id) {
        check_known(r, {"window_kg", "time_window"});
        auto cfg = window_from(r);
        auto t = summary(id);
        auto& d = database();
        json j = pipeline::trial_detail_json(d, t);
        for (auto& p : j["pictures"])
            p["url"] =
                fmt::format("/api/trials/{}/pictures/{}", t.id, p["name"].get<std::string>());
        if (t.status == db::TrialStatus::recording) {
            j["analysis"] = {{"ok", false}, {"message", "the trial is being recorded"}};
            return json_response(200, j.dump());
        }
        pipeline::TrialAnalysis a;
        try {
            a = pipeline::analyse_trial(d, t, cfg);
        } catch (const InputError& e) {
            j["analysis"] = {{"ok", false}, {"message", e.what()}};
            return json_response(200, j.dump());
        }
        j["analysis"] = a.json();
        if (a.flux.ok) j["fit"] = fit(d, t.id, a.flux);
        return json_response(200, j.dump());
    }

    // The least-squares line over the window and its residuals (in g), drawn by the trial page.
    // The analysis's fitted line over the window (one per flowing segment when a stop lies in
    // it) and its residuals (in g), drawn by the trial page. The line is the analysis's own:
    // nothing is fitted here.
    json fit(db::Database& d, std::int64_t id, const analysis::FluxResult& f) {
        if (f.segments.empty()) return nullptr;
        auto s = db::load_samples(d, id);
        const auto m_kg = pipeline::masses_kg(s, id);
        std::vector<double> t, r;
        for (std::size_t i = 0; i < s.size(); ++i)
            for (const auto& seg : f.segments)
                if (s.t_s[i] >= seg.t0_s && s.t_s[i] <= seg.t1_s) {
                    const double kg = m_kg[i];
                    t.push_back(s.t_s[i]);
                    r.push_back((kg - (seg.intercept_kg + f.Q_kg_s * s.t_s[i])) * 1000.0);
                }
        const std::size_t stride = std::max<std::size_t>(1, t.size() / 2000);
        json rt = json::array(), rg = json::array(), segs = json::array();
        for (std::size_t i = 0; i < t.size(); i += stride) rt.push_back(t[i]), rg.push_back(r[i]);
        for (const auto& seg : f.segments)
            segs.push_back(
                {{"t_s", {seg.t0_s, seg.t1_s}}, {"intercept_kg", num(seg.intercept_kg)}});
        const auto& first = f.segments.front();
        return {{"slope_kg_s", num(f.Q_kg_s)},
                {"intercept_kg", num(first.intercept_kg)},
                {"t_s", {first.t0_s, f.segments.back().t1_s}},
                {"segments", segs},
                {"residuals", {{"t_s", rt}, {"r_g", rg}, {"every", stride}}}};
    }

    Reply samples(const Request& r, std::int64_t id) {
        check_known(r, {"max"});
        std::int64_t max = 5000;
        if (auto m = text_param(r, "max")) max = whole(*m, "max", 2, 200000);
        auto t = summary(id);
        auto& d = database();
        // The samples and the last seq agree while a recorder adds rows.
        auto snapshot = db::load_samples_snapshot(d, t.id);
        const auto& s = snapshot.samples;
        const auto last_seq = snapshot.last_seq;
        const std::size_t n = s.size();
        // Every k-th sample, and the last one: the plot's shape in at most `max` points.
        const auto mx = static_cast<std::size_t>(max);
        const std::size_t stride = n <= mx ? 1 : (n - 1 + mx - 2) / (mx - 1);
        std::vector<std::size_t> pick;
        for (std::size_t i = 0; i < n; i += stride) pick.push_back(i);
        if (n > 0 && pick.back() != n - 1) pick.push_back(n - 1);
        json ts = json::array(), ms = json::array(), st = json::array();
        const auto m_g = pipeline::masses_g(s, t.id);
        for (auto i : pick) {
            ts.push_back(s.t_s[i]);
            ms.push_back(m_g[i]);
            st.push_back(s.stable[i] ? 1 : 0);
        }
        return json_response(200, json{{"trial_id", t.id},
                                       {"status", t.status},
                                       {"total", n},
                                       {"every", stride},
                                       {"last_seq", last_seq ? json(*last_seq) : json(nullptr)},
                                       {"t_s", ts},
                                       {"m_g", ms},
                                       {"stable", st}}
                                      .dump());
    }

    // One stored picture's PNG (no-cache: another database may be served at the same address).
    Reply picture(const Request& r, std::int64_t id, const std::string& name) {
        check_known(r, {});
        auto t = summary(id);
        auto p = db::load_trial_picture(database(), t.id, name);
        if (!p) {
            std::string names;
            for (const auto& q : db::list_trial_pictures(database(), t.id))
                names += fmt::format("{}{}", names.empty() ? "" : ", ", q.name);
            return error_response(404,
                                  fmt::format("trial {} has no picture '{}' ({})", t.id, name,
                                              names.empty() ? "it has none" : "it has: " + names));
        }
        return Response{200, "image/png", std::move(p->png), "no-cache"};
    }

    Reply analyses(const Request& r, std::int64_t id) {
        check_known(r, {});
        auto t = summary(id);
        json out = json::array();
        for (const auto& a : db::trial_analysis_records(database(), t.id))
            out.push_back({{"id", a.id},
                           {"method", a.method},
                           {"version", a.version},
                           {"params", json::parse(a.params_json, nullptr, false)},
                           {"results", json::parse(a.results_json, nullptr, false)},
                           {"created_utc", a.created_utc}});
        return json_response(200, out.dump());
    }

    Reply campaign(const Request& r) {
        std::vector<const char*> known(filter_params);
        for (const char* k :
             {"window_kg", "time_window", "phi_ff", "threshold", "prefer_reparse", "accept_curved"})
            known.push_back(k);
        check_known(r, known);
        auto cfg = window_from(r);
        pipeline::FilterArgs fa = filter_from(r);
        if (fa.status) throw BadParam("a campaign uses complete trials only: no status parameter");
        auto f = fa.filter(pipeline::ParamNames::query);
        analysis::CampaignConfig cc;
        cc.phi_ff_given = number_param(r, "phi_ff");
        if (auto th = number_param(r, "threshold")) cc.ratio_threshold = *th;
        try {
            cc.validate();
        } catch (const std::invalid_argument& e) {
            throw BadParam(e.what());
        }
        auto flag = [&](const char* name) {
            const auto v = text_param(r, name);
            if (v && *v != "0" && *v != "1")
                throw BadParam(fmt::format("{} must be 0 or 1, not '{}'", name, *v));
            return v && *v == "1";
        };
        auto run = pipeline::analyse_campaign_from_db(
            database(), f, {cfg, flag("prefer_reparse"), flag("accept_curved")}, cc);
        json j = run.json(pipeline::ParamNames::query);
        j["curves"] = curves(run);
        return json_response(200, j.dump());
    }

    // Each fitted law as F(D/d) over the campaign's range, for the F vs D/d plot. Every law's F is
    // a function of D/d alone (d and the density cancel against Q_ff) and, for the three with a
    // bulk density, of phi_b: one curve serves the campaign, drawn with its mean phi_b.
    json curves(const pipeline::CampaignRun& run) {
        const auto& r = run.result;
        json out = json::array();
        if (!r.ok || r.groups.empty()) return out;
        double lo = 1e9, hi = 0;
        for (const auto& g : r.groups) {
            lo = std::min(lo, g.ratio());
            hi = std::max(hi, g.ratio());
        }
        lo = std::max(1.05, lo * 0.8);
        hi = hi * 1.25;
        const double phi_b = r.phi_b > 0 ? r.phi_b : 0.6;
        for (const auto& f : r.fits) {
            if (!f.ok) continue;
            auto c = analysis::law_curve(f.law, f.params, phi_b, r.phi_ff.value, lo, hi, 201);
            json y = json::array();
            for (double F : c.F) y.push_back(num(F));
            out.push_back({{"law", f.name}, {"ratio", c.ratio}, {"F", y}});
        }
        return out;
    }

    // Server-sent events for one trial: `samples` (new rows since the last, in g), `status`
    // each second, `end` when the trial stops being recorded. ?after=SEQ resumes a stream.
    Reply live(const Request& r, std::int64_t id) {
        check_known(r, {"after"});
        std::int64_t after = -1;
        if (auto a = text_param(r, "after")) after = whole(*a, "after");
        auto t = summary(id);
        struct State {
            std::int64_t id, after;
            std::chrono::steady_clock::time_point last_status{};
            bool ended = false;
        };
        auto st = std::make_shared<State>(State{t.id, after});
        http::EventStream es;
        es.interval = poll_;
        es.next = [this, st]() -> std::optional<std::string> {
            if (st->ended) return std::nullopt;
            std::string out;
            auto& d = database();
            json seq = json::array(), ts = json::array(), ms = json::array(), wall = json::array();
            for (const auto& x : db::samples_after(d, st->id, st->after, 5000)) {
                st->after = x.seq;
                seq.push_back(x.seq);
                ts.push_back(x.t_s);
                ms.push_back(pipeline::sample_grams(x.value, x.unit, st->id, x.seq));
                wall.push_back(x.wall_unix_s);
            }
            if (!seq.empty())
                out += fmt::format(
                    "event: samples\nid: {}\ndata: {}\n\n", st->after,
                    json{{"seq", seq}, {"t_s", ts}, {"m_g", ms}, {"wall_unix_s", wall}}.dump());
            auto now = std::chrono::steady_clock::now();
            if (now - st->last_status >= std::chrono::seconds(1) || !seq.empty()) {
                auto s = db::find_trial(d, std::to_string(st->id));
                bool more = seq.size() == 5000;  // a backlog: its rows first
                if (now - st->last_status >= std::chrono::seconds(1) ||
                    s.status != db::TrialStatus::recording) {
                    st->last_status = now;
                    auto j = pipeline::trial_json(s);
                    // Whether the balance has a reading now: "overload" or "underload" from
                    // such an event until its end, else null.
                    json load = nullptr;
                    for (const auto& e : db::load_events(d, st->id)) {
                        if (e.kind == "overload" || e.kind == "underload") load = e.kind;
                        if (e.kind == "overload_ended" || e.kind == "underload_ended")
                            load = nullptr;
                    }
                    j["load_state"] = load;
                    out += fmt::format("event: status\ndata: {}\n\n", j.dump());
                }
                if (s.status != db::TrialStatus::recording && !more) {
                    out +=
                        fmt::format("event: end\ndata: {}\n\n", json{{"status", s.status}}.dump());
                    st->ended = true;
                }
            }
            return out;
        };
        return es;
    }

    std::string db_path_;
    const Assets& assets_;
    std::chrono::milliseconds poll_;
    std::unique_ptr<db::Database> db_;
};

}  // namespace

std::filesystem::path default_assets_dir() {
    std::error_code ec;
    auto exe = fs::read_symlink("/proc/self/exe", ec);
    if (ec) return "share/siloflux/web";
    return exe.parent_path().parent_path() / "share" / "siloflux" / "web";
}

std::unique_ptr<http::Handler> make_api(std::string db_path, const Assets& assets,
                                        std::chrono::milliseconds poll) {
    return std::make_unique<Api>(std::move(db_path), assets, poll);
}

}  // namespace siloflux::serve
