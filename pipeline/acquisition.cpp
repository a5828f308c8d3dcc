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
#include "daq/line_probe.hpp"
#include "daq/memory_stream.hpp"
#include "daq/ohaus_protocol.hpp"
#include "daq/pty.hpp"
#include "db/catalog.hpp"

namespace siloflux::pipeline {

using namespace std::chrono_literals;

namespace {

// The recording's end as the database stores it. The recorder sets only these four names.
db::TrialStatus stop_status(db::TrialStatus s) {
    if (s == db::TrialStatus::recording) throw std::logic_error("a recording ended with no status");
    return s;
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
    bool real_time() const override { return inner_->real_time(); }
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

namespace {

// A port held by another program: if that program is a siloflux recording into this database,
// the message names its trial too.
[[noreturn]] void port_in_use(const AcquireOptions& opt, const daq::PortInUse& e) {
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
    throw e;
}

}  // namespace

AcquireResult run_acquisition(const AcquireOptions& options, const std::atomic<bool>& interrupt) {
    AcquireOptions opt = options;
    std::optional<daq::SerialPort> opened;
    try {
        if (opt.find_line_format) {  // the balance's setting, found before anything else
            daq::ProbeOptions po;
            po.setup_timeout = opt.balance.setup_timeout;
            const auto probe = daq::probe_serial_port(opt.serial, po);
            if (!probe.found)
                throw daq::SetupError(fmt::format("{}: {}", opt.serial.port, probe.summary()));
            opt.serial.set_format(*probe.found);
            if (opt.notice) opt.notice(fmt::format("{}: {}", opt.serial.port, probe.summary()));
        }
        opened.emplace(opt.serial);
    } catch (const daq::PortInUse& e) {
        port_in_use(opt, e);
    }
    daq::SerialPort& port = *opened;
    try {
        // A pulled adapter or a balance switched off: the port is opened again by its path.
        return record_from(port, opt, interrupt, [&opt]() -> std::unique_ptr<daq::ByteStream> {
            return std::make_unique<daq::SerialPort>(opt.serial);
        });
    } catch (const daq::NoValidAnswer& e) {
        // Nothing was recorded. The port is closed and the balance's settings searched, so that
        // the message names the right one instead of "check the baud".
        opened.reset();
        daq::ProbeOptions po;
        po.setup_timeout = opt.balance.setup_timeout;
        daq::ProbeResult probe;
        try {
            probe = daq::probe_serial_port(opt.serial, po);
        } catch (const std::exception&) {  // the port went away meanwhile: the first message
            throw e;
        }
        throw daq::NoValidAnswer(
            daq::wrong_setting_message(e.what(), opt.serial.port, opt.serial.format(),
                                       e.bytes_arrived, probe),
            e.bytes_arrived);
    }
}

namespace {

// The settings a trial is recorded with, as its row stores them.
std::string settings_json(const AcquireOptions& opt, const daq::BalanceInfo& balance) {
    nlohmann::json settings = {
        {"port", opt.serial.port},
        {"baud", opt.serial.baud},
        {"format", opt.serial.line_format()},
        {"mode", daq::to_string(opt.balance.mode)},
        {"poll_period_ms", opt.balance.poll_period.count()},
        {"tare", opt.balance.tare},
        {"until_drained", opt.until_drained},
        {"duration_s", opt.duration_s ? nlohmann::json(*opt.duration_s) : nlohmann::json(nullptr)},
        {"balance_model", model_from_version(balance.version)},
        {"balance_serial", balance.serial},
        {"balance_version", balance.version},
        {"unit", balance.unit},
        {"filter_level", nullptr},  // not readable over the interface; set in the balance menu
    };
    return settings.dump();
}

// The link the driver talks through (the port, wrapped by the capture when there is one) and
// the balance on it, set up. Nothing is written before set-up succeeds: a failed one leaves no
// capture behind.
struct Link {
    std::optional<CaptureFile> capture;
    std::optional<CapturingStream> capturing;
    daq::ByteStream* stream = nullptr;
    std::unique_ptr<daq::ByteStream> reopened;  // the port opened again after a disconnect

    Link(daq::ByteStream& port, const AcquireOptions& opt) {
        if (!opt.capture_path.empty()) {
            capture.emplace(opt.capture_path, fmt::format("port={} format={} mode={}",
                                                          opt.serial.port, opt.serial.line_format(),
                                                          daq::to_string(opt.balance.mode)));
            capturing.emplace(port, *capture);
        }
        // After a reconnect the capture is rebound to the port opened again; every time comes
        // from this stream's clock.
        stream = capturing ? static_cast<daq::ByteStream*>(&*capturing) : &port;
    }

    Link(const Link&) = delete;
    Link& operator=(const Link&) = delete;

    daq::BalanceInfo set_up(daq::OhausBalance& balance, const AcquireOptions& opt) {
        try {
            return balance.set_up();
        } catch (...) {
            if (capture) {  // nothing half-written: no trial, no capture
                capture.reset();
                std::error_code ec;
                std::filesystem::remove(opt.capture_path, ec);
            }
            throw;
        }
    }
};

// One trial being recorded: the loop that reads the balance, stores its lines, follows the keys,
// the live line, the stream's stalls and the end of flow, reconnects a balance that went away,
// and at the end closes the trial with its status. Holds what the loop's steps share; the
// trial's writer and queue are opened by record_from, which owns them.
class Recording {
  public:
    Recording(const AcquireOptions& opt, const std::atomic<bool>& interrupt, const Reopen& reopen,
              Link& link, daq::OhausBalance& balance, db::TrialWriter& writer,
              QueuedTrialWriter& queue, const db::TrialStart& start,
              std::vector<db::EventRecord> parent_events, AcquireResult& res)
        : opt_(opt),
          interrupt_(interrupt),
          reopen_(reopen),
          link_(link),
          balance_(balance),
          writer_(writer),
          queue_(queue),
          start_(start),
          parent_events_(std::move(parent_events)),
          res_(res),
          keys_(opt.interactive ? &keys_holder_ : nullptr),
          live_(opt.live_line),
          drain_(start.fill_kg, opt.clog_wait_s),
          t0_(link.stream->now()),
          end_(opt.duration_s ? t0_ + std::chrono::duration_cast<daq::Clock::duration>(
                                          std::chrono::duration<double>(*opt.duration_s))
                              : daq::Clock::time_point::max()),
          recorder_(queue, db::unix_now_s(), res.balance.unit) {
        res_.status = db::TrialStatus::recording;
    }

    // Records until the trial ends; a failure ends it as failed, with the reason.
    void run();
    // Commits what is queued and closes the trial with its status and the events it needs.
    void finish();

  private:
    double since_t0(daq::Clock::time_point t) const {
        return std::chrono::duration<double>(t - t0_).count();
    }
    void begin();
    void poll_keys();
    void step();
    void show_live(double el);
    void watch_line(double t_s);
    void watch_stall(double now_s);
    void watch_wall_clock(double now_s);
    void take(std::vector<daq::ReceivedLine> lines);
    void tell_waits();
    void reconnect(const std::string& why);
    bool ended_while_away(double t_gone, const std::string& why, const std::string& last_error);

    const AcquireOptions& opt_;
    const std::atomic<bool>& interrupt_;
    const Reopen& reopen_;
    Link& link_;
    daq::OhausBalance& balance_;
    db::TrialWriter& writer_;
    QueuedTrialWriter& queue_;
    const db::TrialStart& start_;
    std::vector<db::EventRecord> parent_events_;
    AcquireResult& res_;
    db::LockWaits waits_told_;

    KeyReader keys_holder_;
    KeyReader* keys_;
    LiveLine live_;
    analysis::RunningFlux flux_;
    analysis::DrainDetector drain_;
    std::string note_;
    bool typing_note_ = false;
    double last_mass_g_ = 0;

    daq::Clock::time_point t0_;
    daq::Clock::time_point end_;
    std::uint64_t invalid_seen_ = 0;
    LineRecorder recorder_;
    // The stream's cadence, from its first lines, and its stalls (see AcquireResult).
    std::vector<double> first_gaps_;
    double interval_s_ = 0, last_line_s_ = -1, stalled_since_ = -1, last_cp_s_ = -1;
    // The wall clock against the monotonic one (watch_wall_clock): when it was last looked at,
    // and by how much it was ahead of start + t then.
    double wall_checked_s_ = 0, wall_ahead_s_ = 0;
};

void Recording::watch_line(double t_s) {
    // (The median of the first gaps, known from the 5th, kept from the 10th on: before anything
    // can have disturbed the stream.)
    if (last_line_s_ >= 0 && first_gaps_.size() < 10 && t_s > last_line_s_) {
        first_gaps_.push_back(t_s - last_line_s_);
        if (first_gaps_.size() >= 5) {
            auto g = first_gaps_;
            const auto mid = g.begin() + static_cast<std::ptrdiff_t>(g.size() / 2);
            std::nth_element(g.begin(), mid, g.end());
            interval_s_ = *mid;
        }
    }
    if (stalled_since_ >= 0) {
        queue_.add_event(t_s, "stream_resumed",
                         fmt::format("after {:.1f} s without a line", t_s - stalled_since_));
        ++res_.events;
        live_.finish();
        if (opt_.live_line)
            fmt::print(stderr, "the balance prints again after {:.1f} s\n", t_s - stalled_since_);
        stalled_since_ = -1;
    }
    last_line_s_ = t_s;
}

void Recording::watch_stall(double now_s) {
    if (interval_s_ <= 0 || last_line_s_ < 0 || now_s - last_line_s_ <= 3 * interval_s_) return;
    const bool continuous = opt_.balance.mode == daq::AcquisitionMode::continuous;
    if (stalled_since_ < 0) {
        stalled_since_ = last_line_s_;
        ++res_.stalls;
        queue_.add_event(
            now_s, "stream_stalled",
            fmt::format("no line for {:.1f} s (3 of its {:.3g} s intervals) while "
                        "connected; {}",
                        now_s - last_line_s_, interval_s_,
                        continuous ? "continuous print (CP) sent again" : "polling goes on"));
        ++res_.events;
        live_.finish();
        if (opt_.live_line)
            fmt::print(stderr,
                       "the balance stopped printing at {:.1f} s (no line for {:.1f} s): "
                       "{}\n",
                       last_line_s_, now_s - last_line_s_,
                       continuous ? "asking it again (CP)" : "polling on");
    }
    if (continuous && (last_cp_s_ < 0 || now_s - last_cp_s_ >= 1.0)) {
        balance_.start();  // CP again, at most once a second
        last_cp_s_ = now_s;
    }
}

// The lines of one read, stored and followed by the live view and the end-of-flow rule.
void Recording::take(std::vector<daq::ReceivedLine> lines) {
    for (auto& line : lines) {
        double t_s = since_t0(line.t);
        watch_line(t_s);
        auto g = recorder_.record(t_s, line.bytes, line.parsed);
        if (!g) continue;
        last_mass_g_ = *g;
        flux_.add(t_s, *g);
        if (!opt_.until_drained) continue;
        auto v = drain_.add(t_s, *g);
        if (v.event) {
            queue_.add_event(t_s, v.event->first, v.event->second);
            ++res_.events;
            live_.finish();
            if (opt_.live_line) fmt::print(stderr, "{}: {}\n", v.event->first, v.event->second);
        }
        if (v.end && res_.status == db::TrialStatus::recording) {
            res_.status = db::TrialStatus::complete;
            res_.reason = v.reason;
        }
    }
    if (balance_.invalid_frames() > invalid_seen_) {
        recorder_.add_invalid(balance_.invalid_frames() - invalid_seen_);
        invalid_seen_ = balance_.invalid_frames();
    }
}

// A commit that waited for another process's lock is said once per wait, never silently.
void Recording::tell_waits() {
    auto w = queue_.lock_waits();
    if (w.count == waits_told_.count) return;
    waits_told_ = w;
    live_.finish();
    fmt::print(stderr,
               "the database is locked by another process: {} commit{} waited so far "
               "(longest {:.1f} s); the lines wait in memory, none is lost\n",
               w.count, w.count == 1 ? "" : "s", w.longest_s);
}

// While the balance is away: whether the trial ends (Ctrl-C, q, the duration, --give-up-after),
// with its status and reason set.
bool Recording::ended_while_away(double t_gone, const std::string& why,
                                 const std::string& last_error) {
    if (interrupt_.load()) {
        res_.status = db::TrialStatus::aborted;
        res_.reason = fmt::format("{} while the balance was disconnected ({})",
                                  opt_.interrupt_reason(), last_error);
        return true;
    }
    if (keys_)
        while (auto k = keys_->poll_key())
            if (*k == 'q') {
                res_.status = db::TrialStatus::complete;
                res_.reason = "ended by the operator while the balance was disconnected";
            }
    if (res_.status != db::TrialStatus::recording) return true;
    daq::ByteStream* link = link_.stream;
    if (link->now() >= end_) {
        res_.status = db::TrialStatus::complete;
        res_.reason =
            fmt::format("the duration of {:g} s was reached while the balance was disconnected",
                        *opt_.duration_s);
        return true;
    }
    if (since_t0(link->now()) - t_gone >= opt_.give_up_after_s) {
        res_.status = db::TrialStatus::interrupted;
        res_.reason = fmt::format(
            "the balance was disconnected for {:.0f} s, longer than --give-up-after "
            "{:g} s ({}); the {} samples before it are kept",
            since_t0(link->now()) - t_gone, opt_.give_up_after_s,
            last_error.empty() ? why : last_error, recorder_.samples);
        return true;
    }
    return false;
}

// The device went away. Record the gap, then open the port again by its path with backoff until
// it answers as the same balance, the duration is over or the operator ends the trial; then
// restore the acquisition mode.
void Recording::reconnect(const std::string& why) {
    daq::ByteStream* link = link_.stream;
    const double t_gone = since_t0(link->now());
    queue_.add_event(t_gone, "disconnected", why);
    queue_.commit_soon();
    ++res_.events;
    ++res_.gaps;
    live_.finish();
    if (opt_.live_line)
        fmt::print(stderr, "the balance went away at {:.1f} s ({}): opening {} again ...\n", t_gone,
                   why, opt_.serial.port);
    auto delay = 250ms;
    std::string last_error;
    while (!ended_while_away(t_gone, why, last_error)) {
        try {
            auto fresh = reopen_();
            if (link_.capturing) link_.capturing->rebind(*fresh);
            balance_.rebind(link_.capturing ? static_cast<daq::ByteStream&>(*link_.capturing)
                                            : *fresh);
            link_.reopened = std::move(fresh);
            auto info = balance_.set_up();
            if (info.serial != res_.balance.serial) {
                res_.status = db::TrialStatus::failed;
                res_.reason = fmt::format(
                    "after the disconnect a different balance answered (serial '{}', not '{}')",
                    info.serial, res_.balance.serial);
                return;
            }
            balance_.start();
            double t_back = since_t0(link->now());
            queue_.add_event(t_back, "reconnected", fmt::format("after {:.1f} s", t_back - t_gone));
            ++res_.events;
            if (opt_.live_line)
                fmt::print(stderr, "the balance is back after {:.1f} s\n", t_back - t_gone);
            return;
        } catch (const std::exception& x) {
            last_error = x.what();
        }
        // On the link's clock: a device sleeps, an in-memory stream moves its simulated clock.
        for (auto waited = 0ms; waited < delay && !interrupt_.load(); waited += 50ms)
            link->idle(50ms);
        delay = std::min<std::chrono::milliseconds>(2 * delay, 1000ms);
    }
}

// The trial's first events: the capture's trial, the recording's start, the source's events,
// the tare, and a replayed trial's own events.
void Recording::begin() {
    if (link_.capturing) {  // the capture names its trial: a reparse checks it
        link_.capture->event(link_.capturing->since(t0_), "trial " + res_.uid);
        link_.capture->event(link_.capturing->since(t0_), "recording_started");
    }
    balance_.start();
    queue_.add_event(0.0, "recording_started", daq::to_string(opt_.balance.mode));
    for (const auto& e : opt_.source_events) queue_.add_event(e.t_s, e.kind, e.note);
    if (opt_.balance.tare)
        queue_.add_event(
            0.0, "tared",
            res_.balance.tared_g
                ? fmt::format("{:.2f} g on the pan ({}) was tared before recording{}",
                              *res_.balance.tared_g,
                              res_.balance.tared_stable ? "stable" : "not yet stable",
                              opt_.start.tare_g && *opt_.start.tare_g != *res_.balance.tared_g
                                  ? fmt::format("; --tare-g said {:.2f} g", *opt_.start.tare_g)
                                  : "")
                : std::string("tared before recording; the balance sent no reading of "
                              "the load before the tare"));
    if (start_.parent_trial_id && res_.balance.replay)  // the replayed trial's events, too
        res_.events += copy_trial_events(parent_events_, queue_, res_.balance.replay_speed);
}

// The operator's keys: o marks the opening, m a note (typed, Enter), q ends the trial.
void Recording::poll_keys() {
    while (auto k = keys_->poll_key()) {
        double now_s = since_t0(link_.stream->now());
        if (typing_note_) {
            if (*k == '\n' || *k == '\r') {
                queue_.add_event(now_s, "mark", note_);
                ++res_.events;
                typing_note_ = false;
            } else if (*k == 27) {
                typing_note_ = false;
            } else if (*k == 127 || *k == 8) {
                if (!note_.empty()) note_.pop_back();
            } else if (note_.size() < 200) {
                note_ += *k;
            }
        } else if (*k == 'o') {
            queue_.add_event(now_s, "aperture_opened", "operator's mark");
            ++res_.events;
        } else if (*k == 'm') {
            typing_note_ = true;
            note_.clear();
        } else if (*k == 'q') {
            res_.status = db::TrialStatus::complete;
            res_.reason = "ended by the operator";
        }
    }
}

void Recording::show_live(double el) {
    auto q = flux_.kg_s();
    std::string text = fmt::format(
        "{:7.1f} s  {:10.2f} g  {:6} samples  {:5.1f} Hz  Q {}  bad {}", el, last_mass_g_,
        res_.samples, el >= 1.0 ? static_cast<double>(res_.samples) / el : 0.0,
        q ? fmt::format("{:.4f} kg/s", *q) : std::string("   -      "), res_.bad_lines);
    // The balance's own word that it has no reading, while it lasts.
    if (recorder_.load_state() == daq::ohaus::LineKind::overload)
        text += "  OVERLOAD: over the balance's capacity, no readings";
    else if (recorder_.load_state() == daq::ohaus::LineKind::underload)
        text += "  UNDERLOAD: the pan lifted or below zero, no readings";
    if (typing_note_)
        text += fmt::format("  note: {}_", note_);
    else if (keys_ && keys_->active())
        text += "  [o] opened  [m] mark  [q] end";
    live_.show(el, text);
}

// One pass of the loop: keys, a read of up to 100 ms, its lines stored, the clock checked.
void Recording::step() {
    if (interrupt_.load()) {
        res_.status = db::TrialStatus::aborted;
        res_.reason = opt_.interrupt_reason();
        return;
    }
    if (keys_) {
        poll_keys();
        if (res_.status != db::TrialStatus::recording) return;
    }
    daq::ByteStream* link = link_.stream;
    auto until = std::min(end_, link->now() + 100ms);
    take(balance_.receive(until));
    res_.samples = recorder_.samples;
    res_.bad_lines = recorder_.bad_lines;
    res_.header_lines = recorder_.header_lines;
    res_.overload_lines = recorder_.overload_lines;
    res_.underload_lines = recorder_.underload_lines;
    queue_.check();  // the committing thread's failure (a full disk) ends the trial
    tell_waits();
    auto now = link->now();
    double el = since_t0(now);
    watch_stall(el);
    if (link->real_time()) watch_wall_clock(el);
    if (res_.status == db::TrialStatus::recording && now >= end_) {
        res_.status = db::TrialStatus::complete;
        res_.reason = fmt::format("the duration of {:g} s was reached", *opt_.duration_s);
    }
    show_live(el);
}

// The trial's times run on the monotonic clock from its start; its wall times are the start's
// stamp plus them. Someone setting the computer's clock (by hand, NTP stepping it after a
// resume) changes neither, but it is said: an event with the step, once a second at most.
void Recording::watch_wall_clock(double el) {
    if (el - wall_checked_s_ < 1.0) return;
    wall_checked_s_ = el;
    const double ahead = db::unix_now_s() - recorder_.wall0() - el;
    if (std::abs(ahead - wall_ahead_s_) <= 1.0) return;
    const double step = ahead - wall_ahead_s_;
    wall_ahead_s_ = ahead;
    queue_.add_event(el, "wall_clock_stepped",
                     fmt::format("the computer's clock was set {} by {:.1f} s; the trial's times "
                                 "run on the monotonic clock and its wall times are its start's "
                                 "stamp plus them: neither moved",
                                 step < 0 ? "back" : "forward", std::abs(step)));
    ++res_.events;
}

void Recording::run() {
    try {
        begin();
        while (res_.status == db::TrialStatus::recording) {
            try {
                step();
            } catch (const daq::Disconnected& e) {
                if (!reopen_) throw;
                reconnect(e.what());
            }
        }
        // The trial ends (duration, q, the flow ended): the lines that arrived up to now are
        // read and stored before the stop.
        if (res_.status == db::TrialStatus::complete) take(balance_.drain());
    } catch (const daq::Disconnected& e) {
        res_.status = db::TrialStatus::failed;
        res_.reason = fmt::format("the balance went away: {}", e.what());
    } catch (const std::exception& e) {
        res_.status = db::TrialStatus::failed;
        res_.reason = e.what();
    }
}

void Recording::finish() {
    live_.finish();
    balance_.stop();
    try {
        queue_.close();  // every row queued is committed (or the failure that stopped it is here)
    } catch (const std::exception& e) {
        if (res_.status != db::TrialStatus::failed) {
            res_.status = db::TrialStatus::failed;
            res_.reason = e.what();
        }
    }
    tell_waits();
    res_.samples = writer_.disk_full() ? writer_.samples_committed() : recorder_.samples;
    res_.bad_lines = recorder_.bad_lines;
    res_.header_lines = recorder_.header_lines;
    res_.overload_lines = recorder_.overload_lines;
    res_.underload_lines = recorder_.underload_lines;
    res_.events += recorder_.events;
    if (link_.capture) link_.capture->flush();
    res_.recording_s = since_t0(link_.stream->now());
    res_.rate_hz =
        res_.recording_s > 0 ? static_cast<double>(res_.samples) / res_.recording_s : 0.0;
    res_.lock_waits = waits_told_;
    if (interval_s_ > 0) {
        res_.expected_hz = 1.0 / interval_s_;
        res_.rate_low = res_.rate_hz < 0.9 * res_.expected_hz;
        if (res_.rate_low)
            writer_.add_event(
                res_.recording_s, "rate_low",
                fmt::format("{:.2f} Hz over the trial, {:.0f} % of the stream's own "
                            "{:.2f} Hz ({} stall{})",
                            res_.rate_hz, 100 * res_.rate_hz / res_.expected_hz, res_.expected_hz,
                            res_.stalls, res_.stalls == 1 ? "" : "s"));
    }
    if (waits_told_.count > 0) {
        writer_.add_event(res_.recording_s, "database_waits",
                          fmt::format("{} commit{} waited for another process's lock, {:.2f} s in "
                                      "all, longest {:.2f} s; the lines waited in memory",
                                      waits_told_.count, waits_told_.count == 1 ? "" : "s",
                                      waits_told_.total_s, waits_told_.longest_s));
        ++res_.events;
    }
    writer_.add_event(res_.recording_s, "recording_ended", res_.reason);
    writer_.finish({stop_status(res_.status), res_.reason, res_.samples, res_.bad_lines});
}

}  // namespace

AcquireResult record_from(daq::ByteStream& port, const AcquireOptions& opt,
                          const std::atomic<bool>& interrupt, const Reopen& reopen) {
    // 1. Set-up first, with its own timeout. Nothing is written before it succeeds.
    Link link(port, opt);
    daq::OhausBalance balance(*link.stream, opt.balance);
    AcquireResult res;
    res.balance = link.set_up(balance, opt);
    const db::TrialSource source = res.balance.simulated ? db::TrialSource::simulation
                                   : res.balance.replay  ? db::TrialSource::replay
                                                         : opt.start.source;
    res.source = source;

    // 2. The trial.
    db::Database database(opt.db_path, db::OpenMode::create, db::Durability::full);
    db::TrialStart start = opt.start;
    start.source = source;
    if (res.balance.tared_g && !start.tare_g) start.tare_g = res.balance.tared_g;
    if (res.balance.replay)  // a recorded trial played back by siloflux: a copy of it
        mark_copy(database, start, db::CopyKind::replay, {res.balance.replay_of, "", std::nullopt},
                  res.balance.replay_speed);
    start.settings_json = settings_json(opt, res.balance);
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

    // 3. Record.
    Recording recording(opt, interrupt, reopen, link, balance, writer, queue, start,
                        std::move(parent_events), res);
    recording.run();
    recording.finish();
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
