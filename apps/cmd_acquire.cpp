// ports, sim-scale, acquire.
#include <fmt/format.h>
#include <unistd.h>
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <future>
#include <memory>
#include <thread>

#include "apps/cli.hpp"
#include "core/range.hpp"
#include "daq/line_probe.hpp"
#include "daq/ports.hpp"
#include "daq/pty.hpp"
#include "daq/simulated_balance.hpp"
#include "db/catalog.hpp"
#include "pipeline/acquisition.hpp"
#include "sim/analytic_discharge.hpp"

namespace siloflux::app {

namespace {

struct SerialArgs {
    std::string port, parity = "none", flow = "none";
    std::string baud = "9600";  // a rate, or "auto": find the balance's setting
    unsigned data_bits = 8, stop_bits = 1;
    double setup_timeout_s = 2.0;

    void add(CLI::App* c, bool with_port) {
        if (with_port)
            c->add_option("--port,-p", port,
                          "serial device, e.g. /dev/ttyUSB0 or /dev/serial/by-id/...")
                ->required();
        c->add_option("--baud", baud,
                      "baud rate (the balance's RS-232 menu), or auto: try the Explorer's rates "
                      "(1200-38400) and formats (8N1, 7E1, 7O1, 8E1, 8O1, 7N2) until it answers")
            ->capture_default_str();
        c->add_option("--data-bits", data_bits, "data bits, 7 or 8")->capture_default_str();
        c->add_option("--parity", parity, "none, odd or even")->capture_default_str();
        c->add_option("--stop-bits", stop_bits, "1 or 2")->capture_default_str();
        c->add_option("--flow", flow, "flow control: none, software (XON/XOFF), hardware (RTS/CTS)")
            ->capture_default_str();
        c->add_option("--setup-timeout", setup_timeout_s, "seconds to wait for each set-up answer")
            ->capture_default_str();
    }
    bool auto_baud() const { return baud == "auto"; }
    daq::SerialSettings settings(const std::string& p) const {
        daq::SerialSettings s;
        s.port = p;
        if (!auto_baud()) {
            std::size_t used = 0;
            unsigned long b = 0;
            try {
                b = std::stoul(baud, &used);
            } catch (const std::logic_error&) {
                used = 0;
            }
            if (used == 0 || used != baud.size() || b > 10000000)
                throw UsageError(
                    fmt::format("--baud must be a rate like 9600, or auto, not '{}'", baud));
            s.baud = static_cast<unsigned>(b);
        }
        s.data_bits = data_bits;
        s.parity = daq::parse_parity(parity);
        s.stop_bits = stop_bits;
        s.flow = daq::parse_flow(flow);
        s.validate();
        return s;
    }
    std::chrono::milliseconds timeout() const {
        Range::above(0, 60, "s").require<UsageError>("--setup-timeout", setup_timeout_s);
        return std::chrono::milliseconds(static_cast<long>(setup_timeout_s * 1000.0));
    }
};

void require_device(const std::string& port) {
    std::error_code ec;
    if (!std::filesystem::exists(port, ec))
        throw UsageError(fmt::format("no serial device at {} (see `siloflux ports`)", port));
}

// ---- ports ----------------------------------------------------------------------------------

struct PortsArgs {
    bool probe = false, json = false;
    std::vector<std::string> extra;
    SerialArgs serial;
};

// Probes one port: what to print under it, and its JSON fields.
std::pair<std::string, nlohmann::json> probe_port(const PortsArgs& a, const daq::PortInfo& p) {
    nlohmann::json j = nlohmann::json::object();
    std::string answer;
    try {
        const auto settings = a.serial.settings(p.device);
        daq::ProbeOptions po;
        po.setup_timeout = a.serial.timeout();
        std::optional<daq::ProbeResult> found;
        if (a.serial.auto_baud()) {
            found = daq::probe_serial_port(settings, po);
        } else {
            po.candidates = {settings.format()};
            found = daq::probe_serial_port(settings, po);
            if (!found->found) {  // what the right setting is, not only "check baud"
                const bool bytes = found->bytes_arrived();
                const std::string failure =
                    bytes ? fmt::format("bytes arrive on {} but no valid line at {}", p.device,
                                        settings.format().to_string())
                          : fmt::format("nothing answered on {} at {}", p.device,
                                        settings.format().to_string());
                auto all = daq::probe_serial_port(settings, {{}, po.listen, po.setup_timeout});
                throw std::runtime_error(
                    daq::wrong_setting_message(failure, p.device, settings.format(), bytes, all));
            }
        }
        answer = found->summary();
        if (found->found)
            j["balance"] = {{"version", found->info.version},     {"serial", found->info.serial},
                            {"simulated", found->info.simulated}, {"baud", found->found->baud},
                            {"format", found->found->frame()},    {"use", found->found->flags()}};
        else {
            j["balance"] = nullptr;
            j["error"] = answer;
        }
        j["probe"] = {{"settings_tried", found->tries.size()},
                      {"seconds", found->seconds},
                      {"bytes_arrived", found->bytes_arrived()}};
    } catch (const daq::PortInUse& e) {  // not touched: another program's
        answer = e.pid > 0 ? fmt::format("in use by pid {} ({}): not probed", e.pid,
                                         e.command.empty() ? "?" : e.command)
                           : "in use by another program: not probed";
        j["balance"] = nullptr;
        j["in_use"] = {{"pid", e.pid}, {"command", e.command}};
        j["error"] = e.what();
    } catch (const std::exception& e) {
        answer = e.what();
        j["balance"] = nullptr;
        j["error"] = e.what();
    }
    return {answer, j};
}

int run_ports(const PortsArgs& a) {
    if (a.probe) {  // the line format and timeout are checked once, not reported per port
        try {
            (void)a.serial.settings("probe");
        } catch (const std::invalid_argument& e) {
            throw UsageError(e.what());
        }
        (void)a.serial.timeout();
    }
    // Devices given: those alone (a probe of the balance's port need not wait for the others).
    std::vector<daq::PortInfo> ports;
    if (a.extra.empty()) ports = daq::list_ports();
    for (const auto& e : a.extra) {
        require_device(e);
        // One device given twice (by two names) is probed once: two probes at once on one line
        // would garble each other.
        std::error_code ec;
        const auto real = std::filesystem::weakly_canonical(e, ec);
        const bool listed = std::any_of(ports.begin(), ports.end(), [&](const daq::PortInfo& p) {
            std::error_code ec2;
            return std::filesystem::weakly_canonical(p.device, ec2) == real;
        });
        if (!listed) ports.push_back({e, {}, "given"});
    }
    nlohmann::json out = nlohmann::json::array();
    if (ports.empty() && !a.json)
        fmt::print(
            "no serial ports found (a USB adapter shows up as /dev/ttyUSB0; see "
            "docs/acquisition.md)\n");
    // Each port is probed on a thread of its own: a port with nothing behind it (an on-board
    // UART) takes the whole search, about 5 s, and must not delay the others.
    std::vector<std::future<std::pair<std::string, nlohmann::json>>> probes;
    if (a.probe)
        for (const auto& p : ports)
            probes.push_back(std::async(std::launch::async, [&a, &p] { return probe_port(a, p); }));
    for (std::size_t i = 0; i < ports.size(); ++i) {
        const auto& p = ports[i];
        nlohmann::json j = {{"device", p.device}, {"by_id", p.by_id}, {"driver", p.driver}};
        std::string answer;
        if (a.probe) {
            auto [text, fields] = probes[i].get();
            answer = std::move(text);
            j.update(fields);
        }
        out.push_back(j);
        if (!a.json) {
            fmt::print("{:<16} {:<12}", p.device, p.driver);
            for (const auto& id : p.by_id) fmt::print(" {}", id);
            fmt::print("\n");
            if (a.probe) fmt::print("    {}\n", answer);
        }
    }
    if (a.json) fmt::print("{}\n", out.dump(2));
    return exit_ok;
}

// ---- sim-scale -------------------------------------------------------------------------------

struct SimScaleArgs {
    std::string symlink, style = "manual";
    double flux_g_s = 200.0, open_at_s = 2.0, onset_s = 0.3, fill_g = 3000.0, container_g = 0.0;
    double rate_hz = 10.0, noise_g = 0.01, capacity_g = 6200.0;
    unsigned baud = 9600;
    std::uint64_t seed = 1;
    bool no_ok = false;
    double duration_s = 0.0;
    std::vector<std::string> unplugs;  // "AT,FOR" in seconds
    double junk = 0;
    bool cr_only = false, garble = false, mute = false;
    std::vector<std::string> stalls, unit_switches;  // "AT,FOR" and "AT,UNIT"
    std::vector<std::string> pan_off, busy;          // "AT,FOR"
    std::vector<std::string> noise;                  // "AT,LEN,SPLIT"
    std::vector<double> tares;                       // s
    std::string serial = "SIM-0000001";
    std::string sent_log;  // every intact reading line sent, written at the end
};

// "AT,LEN,SPLIT": a noise burst of LEN bytes before the reading at AT s, split after SPLIT bytes.
daq::LineFaults::NoiseBurst parse_noise(const std::string& text) {
    auto bad = [&] {
        return UsageError(fmt::format(
            "--noise takes AT,LEN,SPLIT (seconds, bytes of noise, the byte of the line after "
            "which it is split), like 3.5,200,7; not '{}'",
            text));
    };
    auto comma = text.find(',');
    if (comma == std::string::npos) throw bad();
    double at = 0, len = 0, split = 0;
    try {
        std::tie(len, split) = parse_pair(text.substr(comma + 1), "--noise");
        std::size_t used = 0;
        at = std::stod(text.substr(0, comma), &used);
        if (used != comma) throw bad();
    } catch (const std::logic_error&) {
        throw bad();
    } catch (const InputError&) {  // parse_pair's, which would ask for two numbers
        throw bad();
    }
    if (!(len >= 1 && len <= 100000 && len == std::floor(len)) ||
        !(split >= 0 && split <= 1000 && split == std::floor(split)))
        throw UsageError(fmt::format(
            "--noise {}: the length must be a whole number of bytes from 1 to 100000 and the "
            "split a whole number from 0 to 1000",
            text));
    return {at, static_cast<std::size_t>(len), static_cast<std::size_t>(split)};
}

int run_sim_scale(const SimScaleArgs& a) {
    sim::AnalyticDischarge model{a.flux_g_s, a.open_at_s, a.onset_s, a.fill_g, a.container_g};
    model.validate();
    daq::SimulatedBalanceConfig cfg;
    cfg.rate_hz = a.rate_hz;
    cfg.noise_g = a.noise_g;
    cfg.capacity_g = a.capacity_g;
    cfg.line.baud = a.baud;
    cfg.seed = a.seed;
    cfg.ok_responses = !a.no_ok;
    cfg.faults.junk_probability = a.junk;
    cfg.faults.cr_only = a.cr_only;
    cfg.faults.garble = a.garble;
    cfg.faults.mute = a.mute;
    for (const auto& st : a.stalls) cfg.faults.stalls.push_back(parse_pair(st, "--stall"));
    for (const auto& st : a.pan_off) cfg.faults.pan_off.push_back(parse_pair(st, "--pan-off"));
    for (const auto& st : a.busy) cfg.faults.busy.push_back(parse_pair(st, "--busy"));
    for (const auto& nb : a.noise) cfg.faults.noise.push_back(parse_noise(nb));
    for (std::size_t i = 0; i < a.tares.size(); ++i) {
        if (!(a.tares[i] >= 0) || (i > 0 && !(a.tares[i] > a.tares[i - 1])))
            throw UsageError(fmt::format(
                "--tare-at takes times of at least 0 s, each after the one before, not {}",
                a.tares[i]));
        cfg.faults.tares.push_back(a.tares[i]);
    }
    if (a.serial.empty() || a.serial.size() > 64 ||
        a.serial.find_first_of("\r\n") != std::string::npos)
        throw UsageError(fmt::format(
            "--serial must be 1 to 64 characters without a line break, not '{}'", a.serial));
    cfg.serial = a.serial;
    cfg.log_good_lines = !a.sent_log.empty();
    for (const auto& us : a.unit_switches) {
        auto comma = us.find(',');
        double at = -1;
        try {
            if (comma == std::string::npos) throw std::invalid_argument("no comma");
            std::size_t used = 0;
            at = std::stod(us.substr(0, comma), &used);
            if (used != comma) throw std::invalid_argument("trailing");
        } catch (const std::exception&) {
            throw UsageError(fmt::format("--unit-switch takes AT,UNIT like 4,kg; not '{}'", us));
        }
        cfg.faults.unit_switches.emplace_back(at, us.substr(comma + 1));
    }
    if (a.style == "manual")
        cfg.style = daq::ohaus::LineStyle::manual;
    else if (a.style == "spec")
        cfg.style = daq::ohaus::LineStyle::spec;
    else
        throw UsageError(fmt::format("--style must be manual or spec, not '{}'", a.style));
    cfg.validate();
    if (a.duration_s < 0) throw UsageError("--duration must be >= 0 s");
    std::vector<pipeline::Unplug> unplugs;
    for (const auto& u : a.unplugs) {
        auto [at, len] = parse_pair(u, "--unplug");
        if (!(at >= 0) || !(len > 0))
            throw UsageError(
                fmt::format("--unplug AT,FOR needs AT >= 0 and FOR > 0 seconds, not '{}'", u));
        if (!unplugs.empty() && at <= unplugs.back().at_s + unplugs.back().for_s)
            throw UsageError(
                fmt::format("--unplug {} starts before the previous unplug has ended", u));
        unplugs.push_back({at, len});
    }
    if (!unplugs.empty() && a.symlink.empty())
        throw UsageError(
            "--unplug needs --symlink PATH: the device comes back at a new /dev/pts path, the "
            "symlink stays");
    daq::SimulatedBalance balance([model](double t) { return model.mass_g(t); }, cfg);
    install_signal_handlers();
    const auto t0 = std::chrono::steady_clock::now();
    pipeline::serve_simulated_balance(
        balance, a.symlink,
        [&](const std::string& path) {
            return fmt::format(
                "simulated {} balance on {}{}: Q = {:g} g/s, opening {:g} s after the first print "
                "command, fill {:g} g. Ctrl-C ends it.",
                cfg.model, path, a.symlink.empty() ? "" : " (" + a.symlink + ")", a.flux_g_s,
                a.open_at_s, a.fill_g);
        },
        [&] {
            return a.duration_s > 0 &&
                   std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() >=
                       a.duration_s;
        },
        interrupted, unplugs);
    fmt::print(stderr, "sim-scale: {} reading lines printed\n", balance.lines_printed());
    if (!a.sent_log.empty()) {
        std::ofstream log(a.sent_log, std::ios::trunc);
        for (const auto& line : balance.good_lines()) log << line << '\n';
        if (!log.flush())
            throw std::runtime_error(fmt::format("cannot write --sent-log {}", a.sent_log));
    }
    return exit_ok;
}

// ---- acquire ----------------------------------------------------------------------------------

struct AcquireArgs {
    SerialArgs serial;
    std::string db, mode = "continuous";
    double period_ms = 100, clog_wait_s = 60, give_up_after_s = 300;
    std::optional<double> duration_s;
    bool until_drained = false, tare = false, json = false, quiet = false;
    std::string grain, aperture, silo, operator_name, notes;
    std::optional<double> fill_kg, tare_g, drop_height_mm, temperature_c, humidity_pct;
    std::string repeat_of, capture;
};

int run_acquire(const AcquireArgs& a) {
    pipeline::AcquireOptions o;
    o.interrupt_reason = interrupt_reason;
    o.serial = a.serial.settings(a.serial.port);
    require_device(o.serial.port);
    o.find_line_format = a.serial.auto_baud();
    o.notice = [](const std::string& text) { fmt::print(stderr, "{}\n", text); };
    o.balance.mode = daq::parse_mode(a.mode);
    if (!(a.period_ms >= 20 && a.period_ms <= 60000))
        throw UsageError(fmt::format("--period-ms must be 20 to 60000, not {}", a.period_ms));
    o.balance.poll_period = std::chrono::milliseconds(static_cast<long>(a.period_ms));
    o.balance.setup_timeout = a.serial.timeout();
    o.balance.tare = a.tare;
    if (a.duration_s && !(*a.duration_s > 0 && *a.duration_s <= 1e7))
        throw UsageError(fmt::format(
            "--duration must be more than 0 s (leave it out to record until q or Ctrl-C), not {}",
            *a.duration_s));
    o.duration_s = a.duration_s;
    o.until_drained = a.until_drained;
    if (!(a.clog_wait_s >= 1 && a.clog_wait_s <= 3600))
        throw UsageError(fmt::format("--clog-wait must be 1 to 3600 s, not {}", a.clog_wait_s));
    o.clog_wait_s = a.clog_wait_s;
    if (!(a.give_up_after_s >= 1 && a.give_up_after_s <= 86400))
        throw UsageError(
            fmt::format("--give-up-after must be 1 to 86400 s, not {}", a.give_up_after_s));
    o.give_up_after_s = a.give_up_after_s;
    o.db_path = a.db;
    o.interactive = !a.quiet;
    o.live_line = !a.quiet;
    o.readability_g = 0.01;
    o.capture_path = a.capture;
    if (!a.capture.empty()) {
        std::error_code ec;
        if (std::filesystem::exists(a.capture, ec))
            throw UsageError(fmt::format(
                "the capture {} exists already; captures are never overwritten", a.capture));
        const auto folder = std::filesystem::absolute(a.capture).parent_path();
        if (!std::filesystem::is_directory(folder, ec))
            throw UsageError(
                fmt::format("--capture {}: there is no folder {}", a.capture, folder.string()));
    }

    auto& s = o.start;
    s.fill_kg = a.fill_kg;
    s.tare_g = a.tare_g;
    s.drop_height_mm = a.drop_height_mm;
    s.temperature_c = a.temperature_c;
    s.humidity_pct = a.humidity_pct;
    s.operator_name = a.operator_name;
    s.notes = a.notes;
    // The trial's metadata, in the ranges a bench can have (the EX602 weighs up to 6.2 kg; the
    // limits are a few times what a lab's silo, container and room can be, not the balance's).
    auto check = [](Range range, const char* flag, const std::optional<double>& x) {
        if (x) range.require<UsageError>(flag, *x);
    };
    check(Range::above(0, 1000, "kg"), "--fill-kg", a.fill_kg);
    check(Range::closed(0, 100000, "g"), "--tare-g", a.tare_g);
    check(Range::closed(0, 10000, "mm"), "--drop-height-mm", a.drop_height_mm);
    check(Range::closed(-40, 60, "°C"), "--temperature-c", a.temperature_c);
    check(Range::closed(0, 100, "%"), "--humidity", a.humidity_pct);
    // Catalog references are checked before the balance is touched.
    if (!a.grain.empty() || !a.aperture.empty() || !a.silo.empty()) {
        std::error_code ec;
        if (!std::filesystem::exists(a.db, ec))
            throw UsageError(
                fmt::format("{} does not exist, so its catalog has no grain, aperture "
                            "or silo yet (see `siloflux catalog load-paper`)",
                            a.db));
        db::Database d(a.db, db::OpenMode::existing);
        if (!a.grain.empty()) s.grain_id = db::find_grain(d, a.grain).id;
        if (!a.aperture.empty()) s.aperture_id = db::find_aperture(d, a.aperture).id;
        if (!a.silo.empty()) s.silo_id = db::find_silo(d, a.silo).id;
        db::check_fit(d, s.grain_id, s.aperture_id, s.silo_id);
    }
    if (!a.repeat_of.empty()) {
        std::error_code ec;
        if (!std::filesystem::exists(a.db, ec))
            throw UsageError(fmt::format("{} does not exist", a.db));
        db::Database d(a.db, db::OpenMode::existing);
        s.parent_trial_id = db::find_trial(d, a.repeat_of).id;
    }
    s.command = command_line;

    install_signal_handlers();
    auto r = pipeline::run_acquisition(o, interrupted);
    if (a.json) {
        nlohmann::json j = {{"trial_id", r.trial_id},
                            {"uid", r.uid},
                            {"status", r.status},
                            {"reason", r.reason},
                            {"source", r.source},
                            {"samples", r.samples},
                            {"bad_lines", r.bad_lines},
                            {"header_lines", r.header_lines},
                            {"overload_lines", r.overload_lines},
                            {"underload_lines", r.underload_lines},
                            {"recording_s", r.recording_s},
                            {"rate_hz", r.rate_hz},
                            {"expected_hz", r.expected_hz},
                            {"stalls", r.stalls},
                            {"rate_low", r.rate_low},
                            {"balance",
                             {{"version", r.balance.version},
                              {"serial", r.balance.serial},
                              {"simulated", r.balance.simulated}}},
                            {"lock_waits",
                             {{"count", r.lock_waits.count},
                              {"total_s", r.lock_waits.total_s},
                              {"longest_s", r.lock_waits.longest_s}}},
                            {"db", a.db}};
        fmt::print("{}\n", j.dump(2));
    } else {
        fmt::print(
            "trial {} ({}) {}: {}; {} samples in {:.1f} s ({:.2f} Hz), {} bad lines; "
            "source {}\n",
            r.trial_id, r.uid, db::to_string(r.status), r.reason, r.samples, r.recording_s,
            r.rate_hz, r.bad_lines, db::to_string(r.source));
        if (r.overload_lines || r.underload_lines)
            fmt::print(
                "{} overload and {} underload lines: the balance had no reading there (over its "
                "capacity, or the pan lifted); they are events of the trial, not samples\n",
                r.overload_lines, r.underload_lines);
        if (r.rate_low)
            fmt::print(
                "rate_low: {:.2f} Hz is below 90 % of the balance's own {:.2f} Hz ({} stall{}): "
                "readings are missing; see the trial's events\n",
                r.rate_hz, r.expected_hz, r.stalls, r.stalls == 1 ? "" : "s");
    }
    return r.status == db::TrialStatus::complete ? exit_ok : exit_failure;
}

}  // namespace

void register_acquisition_commands(CLI::App& app, Action& action) {
    // ports
    auto pa = std::make_shared<PortsArgs>();
    auto* ports =
        app.add_subcommand("ports", "list serial ports; --probe asks each for an OHAUS balance");
    ports->add_flag("--probe", pa->probe, "send PV/PSN to each port and report what answers");
    ports->add_flag("--json", pa->json, "print JSON");
    ports->add_option("devices", pa->extra,
                      "list/probe these devices only (e.g. /dev/ttyUSB0, a pseudo-terminal), "
                      "instead of every port found");
    pa->serial.baud = "auto";
    pa->serial.add(ports, false);
    ports->callback([pa, &action] { action = [pa] { return run_ports(*pa); }; });

    // sim-scale
    auto sa = std::make_shared<SimScaleArgs>();
    auto* ss = app.add_subcommand(
        "sim-scale",
        "a simulated OHAUS Explorer balance on a pseudo-terminal: prints its device path, then "
        "answers like the real balance until Ctrl-C");
    ss->add_option("--symlink", sa->symlink, "also make this symlink to the device");
    ss->add_option("--flux-g-s", sa->flux_g_s, "steady mass flux Q in g/s")->capture_default_str();
    ss->add_option("--open-at", sa->open_at_s,
                   "seconds from the first print command to the opening")
        ->capture_default_str();
    ss->add_option("--onset", sa->onset_s, "seconds for the flux to ramp up to Q")
        ->capture_default_str();
    ss->add_option("--fill-g", sa->fill_g, "grams in the silo; the flow ends when drained")
        ->capture_default_str();
    ss->add_option("--container-g", sa->container_g, "container on the pan, before any tare")
        ->capture_default_str();
    ss->add_option("--rate-hz", sa->rate_hz, "display updates (and CP lines) per second")
        ->capture_default_str();
    ss->add_option("--noise-g", sa->noise_g, "reading noise, standard deviation in g")
        ->capture_default_str();
    ss->add_option("--baud", sa->baud,
                   "the balance's baud rate (1200-38400): a host at another rate gets what a "
                   "mismatched UART delivers (a pty keeps 8N1, so only the rate is modelled)")
        ->capture_default_str();
    ss->add_option("--capacity-g", sa->capacity_g, "above it the balance prints an overload line")
        ->capture_default_str();
    ss->add_option("--seed", sa->seed, "noise seed")
        ->capture_default_str()
        ->check(whole_number_check());
    ss->add_option("--style", sa->style, "line format: manual (the manual's examples) or spec")
        ->capture_default_str();
    ss->add_flag("--no-ok", sa->no_ok, "do not acknowledge commands with OK!");
    ss->add_option("--junk", sa->junk,
                   "fault: chance per line of a burst of line noise before it (0-1)")
        ->capture_default_str();
    ss->add_flag("--cr-only", sa->cr_only, "fault: end lines with CR only");
    ss->add_option(
        "--stall", sa->stalls,
        "fault: AT,FOR: print nothing from AT for FOR seconds (balance time); repeatable");
    ss->add_option("--pan-off", sa->pan_off,
                   "fault: AT,FOR: the pan is lifted off from AT for FOR seconds: underload lines "
                   "(-UL-); repeatable");
    ss->add_option(
        "--busy", sa->busy,
        "fault: AT,FOR: the balance answers and prints ES from AT for FOR seconds; repeatable");
    ss->add_option(
        "--unit-switch", sa->unit_switches,
        "fault: AT,UNIT: the display switches to UNIT (mg, g, kg, ...) at AT seconds; repeatable");
    ss->add_option(
        "--noise", sa->noise,
        "fault: AT,LEN,SPLIT: LEN bytes of line noise without a line end glued before the "
        "reading at AT s, the line sent in two parts split after SPLIT bytes (over 128 "
        "bytes the noise overflows the framer); repeatable, in increasing AT");
    ss->add_option("--tare-at", sa->tares,
                   "fault: the Tare key pressed on the front panel at these seconds: the reading "
                   "falls by the load (a tare_step event, stitched by the analysis); repeatable");
    ss->add_option("--serial", sa->serial,
                   "the serial number the balance answers to PSN (two simulated rigs on one "
                   "database)")
        ->capture_default_str();
    ss->add_option("--sent-log", sa->sent_log,
                   "at the end, write every intact reading line sent to this file, one per line "
                   "(to compare with what a recorder stored)");
    ss->add_flag("--garble", sa->garble,
                 "fault: every byte with its high bit set (what a wrong baud rate looks like)");
    ss->add_flag("--mute", sa->mute,
                 "fault: answer nothing (a wrong port, a balance switched off)");
    ss->add_option("--unplug", sa->unplugs,
                   "AT,FOR: the device vanishes AT seconds after start for FOR seconds, then comes "
                   "back behind "
                   "--symlink (a pulled USB adapter); repeatable");
    ss->add_option("--duration", sa->duration_s,
                   "exit after this many seconds (0: run until Ctrl-C)");
    ss->callback([sa, &action] { action = [sa] { return run_sim_scale(*sa); }; });

    // acquire
    auto aa = std::make_shared<AcquireArgs>();
    auto* ac = app.add_subcommand(
        "acquire",
        "record a trial from the balance into the database (keys: o = aperture opened, m = mark "
        "with a note, q = end; Ctrl-C aborts)");
    aa->serial.add(ac, true);
    add_db_option(ac, aa->db);
    ac->add_option("--mode", aa->mode,
                   "continuous (CP: the balance streams) or poll (IP on a schedule)")
        ->capture_default_str();
    ac->add_option("--period-ms", aa->period_ms, "poll mode: schedule period")
        ->capture_default_str();
    ac->add_option("--duration", aa->duration_s,
                   "seconds of recording after set-up (default: until q or Ctrl-C)");
    ac->add_flag("--until-drained", aa->until_drained, "end the trial when the flow has ended");
    ac->add_option("--clog-wait", aa->clog_wait_s,
                   "with --until-drained and --fill-kg: seconds to wait for a flow that stopped "
                   "with less than 90 % of the fill out (a clog) to resume before ending")
        ->capture_default_str();
    ac->add_option("--give-up-after", aa->give_up_after_s,
                   "seconds a disconnected balance is waited for; then the trial ends "
                   "'interrupted' with the samples it has")
        ->capture_default_str();
    ac->add_flag("--tare", aa->tare, "tare before recording and wait for a stable zero");
    ac->add_option("--grain", aa->grain, "grain batch (catalog name)");
    ac->add_option("--aperture", aa->aperture, "aperture (catalog name, or D in mm)");
    ac->add_option("--silo", aa->silo, "silo (catalog name)");
    ac->add_option("--fill-kg", aa->fill_kg, "mass filled into the silo, kg");
    ac->add_option("--tare-g", aa->tare_g, "container tare, g");
    ac->add_option("--drop-height-mm", aa->drop_height_mm,
                   "drop from the aperture to the container, mm");
    ac->add_option("--temperature-c", aa->temperature_c, "room temperature, °C");
    ac->add_option("--humidity", aa->humidity_pct, "relative humidity, %");
    ac->add_option("--operator", aa->operator_name, "who ran the trial");
    ac->add_option("--notes", aa->notes, "free notes");
    ac->add_option("--capture", aa->capture,
                   "also keep the raw byte stream in this new file (docs/replay-import.md)");
    ac->add_option("--repeat-of", aa->repeat_of, "the trial this one repeats (id or uid)");
    ac->add_flag("--json", aa->json, "print a JSON summary at the end");
    ac->add_flag("--quiet", aa->quiet, "no live line and no keys");
    ac->callback([aa, &action] { action = [aa] { return run_acquire(*aa); }; });
}

}  // namespace siloflux::app
