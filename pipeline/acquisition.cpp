#include "pipeline/acquisition.hpp"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <deque>
#include <thread>

#include "analysis/live.hpp"
#include "pipeline/errors.hpp"
#include "pipeline/line_recorder.hpp"
#include "pipeline/terminal.hpp"
#include "pipeline/trial_copy.hpp"
#include "pipeline/trial_queue.hpp"

#include <filesystem>
#include <optional>
#include "config.hpp"
#include "daq/memory_stream.hpp"
#include "daq/ohaus_protocol.hpp"
#include "daq/pty.hpp"
#include "db/catalog.hpp"

namespace siloflux::pipeline {

using namespace std::chrono_literals;

namespace {

// The recording's end as the database stores it. The recorder sets only these four names.
db::TrialStatus stop_status(const std::string& s) {
    auto st = db::parse_status(s);
    if (!st || *st == db::TrialStatus::recording)
        throw std::logic_error("a recording ended with the status '" + s + "'");
    return *st;
}

// A ByteStream that also writes what passes through it into a capture file.
class CapturingStream final : public daq::ByteStream {
  public:
    CapturingStream(daq::ByteStream& inner, CaptureFile& capture)
        : inner_(&inner), capture_(capture), t0_(inner.now()) {}
    std::size_t read_some(char* buf, std::size_t n, std::chrono::milliseconds timeout) override {
        std::size_t k = inner_->read_some(buf, n, timeout);
        if (k) capture_.received(elapsed(), std::string_view(buf, k));
        return k;
    }
    void write(std::string_view bytes) override {
        capture_.sent(elapsed(), bytes);
        inner_->write(bytes);
    }
    void discard_input() override { inner_->discard_input(); }
    std::string describe() const override { return inner_->describe(); }
    daq::Clock::time_point now() const override { return inner_->now(); }
    void idle(std::chrono::milliseconds d) override { inner_->idle(d); }
    double elapsed() const { return std::chrono::duration<double>(inner_->now() - t0_).count(); }
    void rebind(daq::ByteStream& inner) { inner_ = &inner; }
    double since(daq::Clock::time_point t) const {
        return std::chrono::duration<double>(t - t0_).count();
    }

  private:
    daq::ByteStream* inner_;
    CaptureFile& capture_;
    daq::Clock::time_point t0_;
};

std::string model_from_version(const std::string& pv) {
    auto end = pv.find(' ');
    std::string first = pv.substr(0, end);
    return first.empty() ? "OHAUS" : first;
}

}  // namespace

AcquireResult run_acquisition(const AcquireOptions& opt, const std::atomic<bool>& interrupt) {
    std::optional<daq::SerialPort> opened;
    try {
        opened.emplace(opt.serial);
    } catch (const daq::PortInUse& e) {
        // Another siloflux recording into this database: its trial, too.
        std::error_code ec;
        if (e.pid > 0 && std::filesystem::is_regular_file(opt.db_path, ec)) {
            std::optional<std::int64_t> trial;
            try {
                db::Database d(opt.db_path, db::OpenMode::read_only);
                trial = db::trial_recorded_by(d, e.pid);
            } catch (const std::exception&) {  // (an older schema: the message as it is)
            }
            if (trial)
                throw daq::PortInUse(opt.serial.port, e.pid,
                                     fmt::format("{}, recording trial {}", e.command, *trial));
        }
        throw;
    }
    daq::SerialPort& port = *opened;
    // A pulled adapter or a balance switched off: the port is opened again by its path.
    return record_from(port, opt, interrupt, [&opt]() -> std::unique_ptr<daq::ByteStream> {
        return std::make_unique<daq::SerialPort>(opt.serial);
    });
}

AcquireResult record_from(daq::ByteStream& port, const AcquireOptions& opt,
                          const std::atomic<bool>& interrupt, const Reopen& reopen) {
    // 1. Set-up first, with its own timeout. Nothing is written before it succeeds.
    std::optional<CaptureFile> capture;
    std::optional<CapturingStream> capturing;
    if (!opt.capture_path.empty()) {
        capture.emplace(opt.capture_path,
                        fmt::format("port={} format={} mode={}", opt.serial.port,
                                    opt.serial.line_format(), daq::to_string(opt.balance.mode)));
        capturing.emplace(port, *capture);
    }
    // The link the driver talks through: the port, wrapped by the capture; after a reconnect,
    // the port opened again. Every time comes from its clock.
    daq::ByteStream* link = capturing ? static_cast<daq::ByteStream*>(&*capturing) : &port;
    std::unique_ptr<daq::ByteStream> reopened;
    daq::OhausBalance balance(*link, opt.balance);
    AcquireResult res;
    try {
        res.balance = balance.set_up();
    } catch (...) {
        if (capture) {  // nothing half-written: no trial, no capture
            capture.reset();
            std::error_code ec;
            std::filesystem::remove(opt.capture_path, ec);
        }
        throw;
    }
    const db::TrialSource source = res.balance.simulated ? db::TrialSource::simulation
                                   : res.balance.replay  ? db::TrialSource::replay
                                                         : opt.start.source;
    res.source = db::to_string(source);

    // 2. The trial.
    db::Database database(opt.db_path, db::OpenMode::create, db::Durability::full);
    db::TrialStart start = opt.start;
    start.source = source;
    if (res.balance.tared_g && !start.tare_g) start.tare_g = res.balance.tared_g;
    if (res.balance.replay)  // a recorded trial played back by siloflux: a copy of it
        mark_copy(database, start, db::CopyKind::replay, {res.balance.replay_of, "", std::nullopt},
                  res.balance.replay_speed);
    nlohmann::json settings = {
        {"port", opt.serial.port},
        {"baud", opt.serial.baud},
        {"format", opt.serial.line_format()},
        {"mode", daq::to_string(opt.balance.mode)},
        {"poll_period_ms", opt.balance.poll_period.count()},
        {"tare", opt.balance.tare},
        {"until_drained", opt.until_drained},
        {"duration_s", opt.duration_s ? nlohmann::json(*opt.duration_s) : nlohmann::json(nullptr)},
        {"balance_model", model_from_version(res.balance.version)},
        {"balance_serial", res.balance.serial},
        {"balance_version", res.balance.version},
        {"unit", res.balance.unit},
        {"filter_level", nullptr},  // not readable over the interface; set in the balance menu
    };
    start.settings_json = settings.dump();
    if (!res.balance.serial.empty())
        start.balance_id = db::ensure_balance(database, model_from_version(res.balance.version),
                                              res.balance.serial, std::nullopt, opt.readability_g);
    // The writer never commits by itself (its interval is longer than any trial): the queue
    // in front of it commits, in a thread of its own, so that reading never waits on SQLite.
    db::TrialWriter writer(database, start, std::chrono::hours(24 * 366));
    res.trial_id = writer.id();
    res.uid = writer.uid();
    // (Read before the queue's thread starts: from then on the connection is that thread's.)
    std::vector<db::EventRecord> parent_events;
    if (start.parent_trial_id && res.balance.replay)
        parent_events = db::load_events(database, *start.parent_trial_id);
    QueuedTrialWriter queue(writer, opt.commit_interval);
    db::LockWaits waits_told;

    // 3. Record.
    KeyReader keys_holder;
    KeyReader* keys = opt.interactive ? &keys_holder : nullptr;
    LiveLine live(opt.live_line);
    analysis::RunningFlux flux;
    analysis::DrainDetector drain(start.fill_kg, opt.clog_wait_s);
    std::string note;
    bool typing_note = false;
    double last_mass_g = 0;

    const auto t0 = link->now();
    const double wall0 = db::unix_now_s();
    const auto end = opt.duration_s ? t0 + std::chrono::duration_cast<daq::Clock::duration>(
                                               std::chrono::duration<double>(*opt.duration_s))
                                    : daq::Clock::time_point::max();
    auto since_t0 = [&](daq::Clock::time_point t) {
        return std::chrono::duration<double>(t - t0).count();
    };
    std::uint64_t invalid_seen = 0;
    res.status.clear();
    LineRecorder recorder(queue, wall0, res.balance.unit);
    // The stream's cadence, from its first lines, and its stalls (see AcquireResult).
    std::vector<double> first_gaps;
    double interval_s = 0, last_line_s = -1, stalled_since = -1, last_cp_s = -1;
    auto watch_line = [&](double t_s) {
        // (The median of the first gaps, known from the 5th, kept from the 10th on: before
        // anything can have disturbed the stream.)
        if (last_line_s >= 0 && first_gaps.size() < 10 && t_s > last_line_s) {
            first_gaps.push_back(t_s - last_line_s);
            if (first_gaps.size() >= 5) {
                auto g = first_gaps;
                const auto mid = g.begin() + static_cast<std::ptrdiff_t>(g.size() / 2);
                std::nth_element(g.begin(), mid, g.end());
                interval_s = *mid;
            }
        }
        if (stalled_since >= 0) {
            queue.add_event(t_s, "stream_resumed",
                            fmt::format("after {:.1f} s without a line", t_s - stalled_since));
            ++res.events;
            live.finish();
            if (opt.live_line)
                fmt::print(stderr, "the balance prints again after {:.1f} s\n",
                           t_s - stalled_since);
            stalled_since = -1;
        }
        last_line_s = t_s;
    };
    auto watch_stall = [&](double now_s) {
        if (interval_s <= 0 || last_line_s < 0 || now_s - last_line_s <= 3 * interval_s) return;
        const bool continuous = opt.balance.mode == daq::AcquisitionMode::continuous;
        if (stalled_since < 0) {
            stalled_since = last_line_s;
            ++res.stalls;
            queue.add_event(
                now_s, "stream_stalled",
                fmt::format("no line for {:.1f} s (3 of its {:.3g} s intervals) while "
                            "connected; {}",
                            now_s - last_line_s, interval_s,
                            continuous ? "continuous print (CP) sent again" : "polling goes on"));
            ++res.events;
            live.finish();
            if (opt.live_line)
                fmt::print(stderr,
                           "the balance stopped printing at {:.1f} s (no line for {:.1f} s): "
                           "{}\n",
                           last_line_s, now_s - last_line_s,
                           continuous ? "asking it again (CP)" : "polling on");
        }
        if (continuous && (last_cp_s < 0 || now_s - last_cp_s >= 1.0)) {
            balance.start();  // CP again, at most once a second
            last_cp_s = now_s;
        }
    };
    // The lines of one read, stored and followed by the live view and the end-of-flow rule.
    auto take = [&](std::vector<daq::ReceivedLine> lines) {
        for (auto& line : lines) {
            double t_s = since_t0(line.t);
            watch_line(t_s);
            auto g = recorder.record(t_s, line.bytes, line.parsed);
            if (g) {
                last_mass_g = *g;
                flux.add(t_s, *g);
                if (opt.until_drained) {
                    auto v = drain.add(t_s, *g);
                    if (v.event) {
                        queue.add_event(t_s, v.event->first, v.event->second);
                        ++res.events;
                        live.finish();
                        if (opt.live_line)
                            fmt::print(stderr, "{}: {}\n", v.event->first, v.event->second);
                    }
                    if (v.end && res.status.empty()) {
                        res.status = "complete";
                        res.reason = v.reason;
                    }
                }
            }
        }
        if (balance.invalid_frames() > invalid_seen) {
            recorder.add_invalid(balance.invalid_frames() - invalid_seen);
            invalid_seen = balance.invalid_frames();
        }
    };
    // A commit that waited for another process's lock is said once per wait, never silently.
    auto tell_waits = [&] {
        auto w = queue.lock_waits();
        if (w.count == waits_told.count) return;
        waits_told = w;
        live.finish();
        fmt::print(stderr,
                   "the database is locked by another process: {} commit{} waited so far "
                   "(longest {:.1f} s); the lines wait in memory, none is lost\n",
                   w.count, w.count == 1 ? "" : "s", w.longest_s);
    };
    // The device went away. Record the gap, then open the port again by its path with backoff
    // until it answers as the same balance, the duration is over or the operator ends the trial;
    // then restore the acquisition mode.
    auto reconnect = [&](const std::string& why) {
        const double t_gone = since_t0(link->now());
        queue.add_event(t_gone, "disconnected", why);
        queue.commit_soon();
        ++res.events;
        ++res.gaps;
        live.finish();
        if (opt.live_line)
            fmt::print(stderr, "the balance went away at {:.1f} s ({}): opening {} again ...\n",
                       t_gone, why, opt.serial.port);
        auto delay = 250ms;
        std::string last_error;
        for (;;) {
            if (interrupt.load()) {
                res.status = "aborted";
                res.reason = fmt::format("{} while the balance was disconnected ({})",
                                         opt.interrupt_reason(), last_error);
                break;
            }
            if (keys)
                while (auto k = keys->poll_key())
                    if (*k == 'q') {
                        res.status = "complete";
                        res.reason = "ended by the operator while the balance was disconnected";
                    }
            if (!res.status.empty()) break;
            if (link->now() >= end) {
                res.status = "complete";
                res.reason = fmt::format(
                    "the duration of {:g} s was reached while the balance was disconnected",
                    *opt.duration_s);
                break;
            }
            if (since_t0(link->now()) - t_gone >= opt.give_up_after_s) {
                res.status = "interrupted";
                res.reason = fmt::format(
                    "the balance was disconnected for {:.0f} s, longer than --give-up-after "
                    "{:g} s ({}); the {} samples before it are kept",
                    since_t0(link->now()) - t_gone, opt.give_up_after_s,
                    last_error.empty() ? why : last_error, recorder.samples);
                break;
            }
            try {
                auto fresh = reopen();
                if (capturing) capturing->rebind(*fresh);
                balance.rebind(capturing ? static_cast<daq::ByteStream&>(*capturing) : *fresh);
                reopened = std::move(fresh);
                auto info = balance.set_up();
                if (info.serial != res.balance.serial) {
                    res.status = "failed";
                    res.reason = fmt::format(
                        "after the disconnect a different balance answered (serial '{}', not '{}')",
                        info.serial, res.balance.serial);
                    break;
                }
                balance.start();
                double t_back = since_t0(link->now());
                queue.add_event(t_back, "reconnected",
                                fmt::format("after {:.1f} s", t_back - t_gone));
                ++res.events;
                if (opt.live_line)
                    fmt::print(stderr, "the balance is back after {:.1f} s\n", t_back - t_gone);
                break;
            } catch (const std::exception& x) {
                last_error = x.what();
            }
            // On the link's clock: a device sleeps, an in-memory stream moves its simulated clock.
            for (auto waited = 0ms; waited < delay && !interrupt.load(); waited += 50ms)
                link->idle(50ms);
            delay = std::min<std::chrono::milliseconds>(2 * delay, 1000ms);
        }
    };
    try {
        if (capturing) {  // the capture names its trial: a reparse checks it
            capture->event(capturing->since(t0), "trial " + res.uid);
            capture->event(capturing->since(t0), "recording_started");
        }
        balance.start();
        queue.add_event(0.0, "recording_started", daq::to_string(opt.balance.mode));
        for (const auto& e : opt.source_events) queue.add_event(e.t_s, e.kind, e.note);
        if (opt.balance.tare)
            queue.add_event(
                0.0, "tared",
                res.balance.tared_g
                    ? fmt::format("{:.2f} g on the pan ({}) was tared before recording{}",
                                  *res.balance.tared_g,
                                  res.balance.tared_stable ? "stable" : "not yet stable",
                                  opt.start.tare_g && *opt.start.tare_g != *res.balance.tared_g
                                      ? fmt::format("; --tare-g said {:.2f} g", *opt.start.tare_g)
                                      : "")
                    : std::string("tared before recording; the balance sent no reading of "
                                  "the load before the tare"));
        if (start.parent_trial_id && res.balance.replay)  // the replayed trial's events, too
            res.events += copy_trial_events(parent_events, queue, res.balance.replay_speed);
        while (res.status.empty()) {
            try {
                if (interrupt.load()) {
                    res.status = "aborted";
                    res.reason = opt.interrupt_reason();
                    break;
                }
                if (keys) {
                    while (auto k = keys->poll_key()) {
                        double now_s = since_t0(link->now());
                        if (typing_note) {
                            if (*k == '\n' || *k == '\r') {
                                queue.add_event(now_s, "mark", note);
                                ++res.events;
                                typing_note = false;
                            } else if (*k == 27) {
                                typing_note = false;
                            } else if (*k == 127 || *k == 8) {
                                if (!note.empty()) note.pop_back();
                            } else if (note.size() < 200) {
                                note += *k;
                            }
                        } else if (*k == 'o') {
                            queue.add_event(now_s, "aperture_opened", "operator's mark");
                            ++res.events;
                        } else if (*k == 'm') {
                            typing_note = true;
                            note.clear();
                        } else if (*k == 'q') {
                            res.status = "complete";
                            res.reason = "ended by the operator";
                        }
                    }
                    if (!res.status.empty()) break;
                }
                auto until = std::min(end, link->now() + 100ms);
                take(balance.receive(until));
                res.samples = recorder.samples;
                res.bad_lines = recorder.bad_lines;
                res.header_lines = recorder.header_lines;
                queue.check();  // the committing thread's failure (a full disk) ends the trial
                tell_waits();
                auto now = link->now();
                double el = since_t0(now);
                watch_stall(el);
                if (res.status.empty() && now >= end) {
                    res.status = "complete";
                    res.reason = fmt::format("the duration of {:g} s was reached", *opt.duration_s);
                }
                auto q = flux.kg_s();
                std::string text = fmt::format(
                    "{:7.1f} s  {:10.2f} g  {:6} samples  {:5.1f} Hz  Q {}  bad {}", el,
                    last_mass_g, res.samples,
                    el >= 1.0 ? static_cast<double>(res.samples) / el : 0.0,
                    q ? fmt::format("{:.4f} kg/s", *q) : std::string("   -      "), res.bad_lines);
                if (typing_note)
                    text += fmt::format("  note: {}_", note);
                else if (keys && keys->active())
                    text += "  [o] opened  [m] mark  [q] end";
                live.show(el, text);
            } catch (const daq::Disconnected& e) {
                if (!reopen) throw;
                reconnect(e.what());
            }
        }
        // The trial ends (duration, q, the flow ended): the lines that arrived up to now are
        // read and stored before the stop.
        if (res.status == "complete") take(balance.drain());
    } catch (const daq::Disconnected& e) {
        res.status = "failed";
        res.reason = fmt::format("the balance went away: {}", e.what());
    } catch (const std::exception& e) {
        res.status = "failed";
        res.reason = e.what();
    }
    live.finish();
    balance.stop();
    try {
        queue.close();  // every row queued is committed (or the failure that stopped it is here)
    } catch (const std::exception& e) {
        if (res.status != "failed") {
            res.status = "failed";
            res.reason = e.what();
        }
    }
    tell_waits();
    res.samples = writer.disk_full() ? writer.samples_committed() : recorder.samples;
    res.bad_lines = recorder.bad_lines;
    res.header_lines = recorder.header_lines;
    res.events += recorder.events;
    if (capture) capture->flush();
    res.recording_s = since_t0(link->now());
    res.rate_hz = res.recording_s > 0 ? static_cast<double>(res.samples) / res.recording_s : 0.0;
    res.lock_waits = waits_told;
    if (interval_s > 0) {
        res.expected_hz = 1.0 / interval_s;
        res.rate_low = res.rate_hz < 0.9 * res.expected_hz;
        if (res.rate_low)
            writer.add_event(res.recording_s, "rate_low",
                             fmt::format("{:.2f} Hz over the trial, {:.0f} % of the stream's own "
                                         "{:.2f} Hz ({} stall{})",
                                         res.rate_hz, 100 * res.rate_hz / res.expected_hz,
                                         res.expected_hz, res.stalls, res.stalls == 1 ? "" : "s"));
    }
    if (waits_told.count > 0) {
        writer.add_event(res.recording_s, "database_waits",
                         fmt::format("{} commit{} waited for another process's lock, {:.2f} s in "
                                     "all, longest {:.2f} s; the lines waited in memory",
                                     waits_told.count, waits_told.count == 1 ? "" : "s",
                                     waits_told.total_s, waits_told.longest_s));
        ++res.events;
    }
    writer.add_event(res.recording_s, "recording_ended", res.reason);
    writer.finish({stop_status(res.status), res.reason, res.samples, res.bad_lines});
    return res;
}

}  // namespace siloflux::pipeline

namespace siloflux::pipeline {

namespace {

void point_symlink(const std::string& symlink, const std::string& target) {
    std::error_code ec;
    if (std::filesystem::exists(std::filesystem::symlink_status(symlink, ec))) {
        if (!std::filesystem::is_symlink(symlink, ec))
            throw std::invalid_argument(
                fmt::format("--symlink {} exists and is not a symlink", symlink));
        std::filesystem::remove(symlink, ec);
    }
    std::filesystem::create_symlink(target, symlink, ec);
    if (ec)
        throw std::runtime_error(
            fmt::format("cannot create the symlink {}: {}", symlink, ec.message()));
}

}  // namespace

void serve_simulated_balance(daq::SimulatedBalance& balance, const std::string& symlink,
                             const std::function<std::string(const std::string&)>& banner,
                             const std::function<bool()>& finished,
                             const std::atomic<bool>& interrupt,
                             const std::vector<Unplug>& unplugs) {
    if (!unplugs.empty() && symlink.empty())
        throw std::invalid_argument(
            "an unplug needs --symlink: the device comes back at a new /dev/pts path");
    const auto t0 = std::chrono::steady_clock::now();
    auto since = [&] {
        return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    };
    std::size_t next_unplug = 0;
    bool first = true;
    for (;;) {
        auto pty = std::make_unique<daq::PseudoTerminal>();
        if (!symlink.empty()) point_symlink(symlink, pty->slave_path());
        if (first) {
            fmt::print("{}\n", pty->slave_path());
            std::fflush(stdout);
            fmt::print(stderr, "{}\n", banner(pty->slave_path()));
            first = false;
        } else {
            fmt::print(stderr, "plugged in again: {} -> {}\n", symlink, pty->slave_path());
        }
        std::atomic<bool> stop{false};
        std::thread server([&] { daq::serve_pty(pty->master_fd(), balance, stop, t0); });
        bool unplug = false;
        while (!interrupt.load() && !finished()) {
            if (next_unplug < unplugs.size() && since() >= unplugs[next_unplug].at_s) {
                unplug = true;
                break;
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
        stop.store(true);
        server.join();
        std::error_code ec;
        if (!symlink.empty()) std::filesystem::remove(symlink, ec);
        if (!unplug) break;
        // Unplugged: the pty goes (the client's reads fail), the path vanishes for a while.
        fmt::print(stderr, "unplugged at {:.1f} s for {:g} s\n", since(),
                   unplugs[next_unplug].for_s);
        const double back = since() + unplugs[next_unplug].for_s;
        ++next_unplug;
        pty.reset();
        while (since() < back && !interrupt.load() && !finished())
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        if (interrupt.load() || finished()) break;
    }
}

AcquireResult acquire_from_simulated(daq::SimulatedBalance& balance, AcquireOptions options,
                                     const std::atomic<bool>& interrupt, std::string* port) {
    daq::PseudoTerminal pty;
    std::atomic<bool> stop{false};
    std::thread server([&] { daq::serve_pty(pty.master_fd(), balance, stop); });
    struct Join {  // the server stops and is joined however the acquisition ends
        std::atomic<bool>& stop;
        std::thread& t;
        ~Join() {
            stop.store(true);
            t.join();
        }
    } join{stop, server};
    options.serial.port = pty.slave_path();
    if (port) *port = pty.slave_path();
    return run_acquisition(options, interrupt);
}

AcquireResult acquire_from_memory(daq::SimulatedBalance& balance, AcquireOptions options,
                                  const std::atomic<bool>& interrupt) {
    daq::MemoryBalanceStream stream(balance);
    options.serial.port = "memory";
    options.interactive = false;
    return record_from(stream, options, interrupt);
}

}  // namespace siloflux::pipeline
