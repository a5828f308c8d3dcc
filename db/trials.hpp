// The trial documents: start (immutable), samples, raw lines, events, stop (always written).
// TrialWriter is the only writer of a trial; the readers below never write.
#pragma once

#include <nlohmann/json_fwd.hpp>

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "db/database.hpp"

namespace SQLite {
class Statement;
class Transaction;
}  // namespace SQLite

namespace siloflux::db {

enum class CopyKind { replay, reparse, import };
const char* to_string(CopyKind k);
std::optional<CopyKind> parse_copy_kind(std::string_view s);  // nullopt for anything else

// Where a trial's readings came from, and how it ended (a trial without a stop is recording):
// enums here, their names in the file.
enum class TrialSource { bench, simulation, replay, liggghts, import };
enum class TrialStatus { recording, complete, aborted, failed, interrupted };
const char* to_string(TrialSource s);
const char* to_string(TrialStatus s);
std::optional<TrialSource> parse_source(std::string_view s);  // nullopt for any other text
std::optional<TrialStatus> parse_status(std::string_view s);
// JSON holds the names, never the enums' numbers.
void to_json(nlohmann::json& j, CopyKind k);
void to_json(nlohmann::json& j, TrialSource s);
void to_json(nlohmann::json& j, TrialStatus s);
// The names, for a message: "bench, simulation, replay, liggghts or import".
std::string source_names();
std::string status_names();

struct TrialStart {
    TrialSource source = TrialSource::bench;
    std::optional<std::int64_t> grain_id, aperture_id, silo_id, balance_id, parent_trial_id, seed;
    std::optional<double> fill_kg, tare_g, drop_height_mm, temperature_c, humidity_pct;
    std::string operator_name, notes, command;
    std::string settings_json = "{}";  // acquisition settings: port, baud, mode, balance...
    std::string scenario_json;         // simulations: the scenario
    // A copy of a discharge recorded before (a replay, a reparse of its capture, an import of a
    // siloflux export): what kind, the original's uid (also when it is not in this database),
    // and the copy's clock against the original's (2: played twice as fast and recorded in
    // real time; 1: the original times). A campaign counts one trial per discharge.
    std::optional<CopyKind> copy_kind;
    std::string copy_of_uid;
    std::optional<double> time_scale;
    // Kept by a copy that restores a trial's documents whole (an import of a siloflux export):
    // when the original was created and by which version. Empty: now, this version.
    std::string created_utc{}, recorded_version{};
    // Where an import's bytes came from: the SHA-256 of the file (or of a LIGGGHTS run's
    // manifest and mass file), so that the same bytes are imported once; and, for a copy, what
    // made it (`copy_json`: the file, its format, the command, when). Both are a copy's own.
    std::string source_digest{}, copy_json{};
};

struct SampleRow {
    std::int64_t seq = 0;
    double t_s = 0;          // monotonic, from the trial's start
    double wall_unix_s = 0;  // wall clock
    double value = 0;        // as the balance sent it, in `unit`
    std::string unit;
    bool stable = true;
    std::string raw;  // the line as received, escaped (ohaus::escape_raw)
};

struct TrialStop {
    TrialStatus status = TrialStatus::complete;  // (never recording)
    std::string reason;
    std::int64_t sample_count = 0;
    std::int64_t bad_line_count = 0;
    std::string stopped_utc{};  // empty: now (a copy keeps the original's)
};

// An event as stored.
struct EventRecord {
    std::optional<double> t_s;
    std::string kind, note;
    std::string created_utc{};
};

// Seconds after which a recorder's heartbeat counts as stale (it beats at every commit, at
// least once per second).
inline constexpr double heartbeat_stale_s = 10.0;

// The disk holding the database is full (SQLITE_FULL). The batch since the last commit is lost;
// the trial can still be finished: the writer keeps a reserve file beside the database (256 KiB)
// and gives that room back for the stop record.
class DiskFull : public std::runtime_error {
  public:
    using std::runtime_error::runtime_error;
};

// Where a recorder puts a trial's rows: the TrialWriter itself (imports, replays: one thread),
// or a queue in front of it that a thread of its own commits (the bench, where reading the port
// must never wait on the database: pipeline's QueuedTrialWriter).
class TrialSink {
  public:
    virtual ~TrialSink() = default;
    virtual void add_sample(const SampleRow& s) = 0;
    virtual void add_raw_line(double t_s, std::string_view kind, std::string_view raw) = 0;
    virtual void add_event(std::optional<double> t_s, std::string_view kind,
                           std::string_view note = {}) = 0;
};

// Waits for another process's write lock on the database (two rigs on one file, a reader
// upgrading, an import): how many commits had to wait, and for how long.
struct LockWaits {
    std::int64_t count = 0;
    double total_s = 0, longest_s = 0;
};

class TrialWriter final : public TrialSink {
  public:
    // Records any interrupted trials first (see recover_interrupted), then writes the start
    // document. Rows are committed in batches, at least every `commit_interval`.
    TrialWriter(Database& db, const TrialStart& start,
                std::chrono::milliseconds commit_interval = std::chrono::milliseconds(1000));
    // A trial left without finish() (an exception unwinding) gets a 'failed' stop. Never throws.
    ~TrialWriter() override;
    TrialWriter(const TrialWriter&) = delete;
    TrialWriter& operator=(const TrialWriter&) = delete;

    std::int64_t id() const { return id_; }
    const std::string& uid() const { return uid_; }

    void add_sample(const SampleRow& s) override;
    void add_raw_line(double t_s, std::string_view kind, std::string_view raw) override;
    void add_event(std::optional<double> t_s, std::string_view kind,
                   std::string_view note = {}) override;
    // An event of a copy that restores the original's documents: with its own created_utc.
    void restore_event(const EventRecord& e);
    // Commits if the interval has passed since the last commit (call it when idle, too).
    void maybe_commit();
    // Commits now and beats the heartbeat.
    void commit();
    // Opens the next batch's transaction with the database's write lock taken at once (BEGIN
    // IMMEDIATE). While another process holds that lock it waits up to `patience`, then returns
    // false: nothing was written, the caller keeps its rows and tries again later. Every wait
    // is counted in lock_waits(). True when a batch is open (also one opened before).
    bool try_begin(std::chrono::milliseconds patience);
    const LockWaits& lock_waits() const { return waits_; }
    // Commits and writes the stop document, waiting for the write lock as long as it takes.
    // After a DiskFull its sample count is the samples committed, whatever `stop` says.
    void finish(const TrialStop& stop);
    bool finished() const { return finished_; }
    bool disk_full() const { return full_; }
    std::int64_t samples_committed() const { return samples_committed_; }

  private:
    void begin_if_needed();
    [[noreturn]] void on_full(const std::string& what);
    Database& db_;
    std::string reserve_path_;
    bool full_ = false;
    std::int64_t samples_committed_ = 0;
    std::int64_t id_ = 0;
    std::string uid_;
    std::chrono::milliseconds interval_;
    std::chrono::steady_clock::time_point last_commit_;
    std::unique_ptr<SQLite::Transaction> tx_;
    struct SampleInsert;  // the sample insert on the C API (the hot path)
    std::unique_ptr<SampleInsert> ins_sample_;
    std::unique_ptr<SQLite::Statement> ins_raw_, ins_event_, beat_;
    std::int64_t samples_ = 0;
    bool finished_ = false;
    LockWaits waits_;
};

// The trial a process of this host is recording now (the recorders' table), if any: what a
// second program on the same port is told.
std::optional<std::int64_t> trial_recorded_by(const Database& db, long pid);

// Gives every trial that has no stop document, no live recorder and a stale heartbeat an
// 'interrupted' stop and a 'recovered' event. Called by writers only. Returns how many.
int recover_interrupted(Database& db);

struct TrialFilter {
    std::optional<std::string> grain;  // grain batch name
    std::optional<double> d_mm;        // matched within the batch's std. deviation
    std::optional<double> D_mm, D_min_mm, D_max_mm, ratio_min, ratio_max;
    std::optional<std::string> since_utc, until_utc;  // ISO 8601 prefixes, compared as text
    std::optional<TrialStatus> status;
    std::optional<TrialSource> source;
    bool excluded_only = false;  // only excluded trials
    bool include_excluded = true;
    std::optional<std::int64_t> id;  // just this trial
};

struct TrialSummary {
    std::int64_t id = 0;
    std::string uid;
    TrialStatus status = TrialStatus::recording;  // a trial without a stop is recording
    TrialSource source = TrialSource::bench;
    std::string created_utc, grain, aperture, reason;
    std::optional<double> d_mm, D_mm, ratio, fill_kg, rho_kg_m3, phi_cyl;
    std::int64_t samples = 0, bad_lines = 0;
    bool excluded = false;
    std::string exclusion_reason;
    std::string silo, operator_name, notes;
    std::optional<std::int64_t> parent_trial_id;
    std::optional<CopyKind> copy_kind;
    std::string copy_of_uid;
    std::optional<double> time_scale;
    // The uid of the discharge this trial records: its own, or the original's for a copy.
    const std::string& discharge_uid() const { return copy_of_uid.empty() ? uid : copy_of_uid; }
};

// A UTC time as a filter takes it (since, until): YYYY-MM-DD, optionally followed by THH:MM,
// :SS and .fff (a space for the T, and a trailing Z, allowed). Returns it as the trials'
// created_utc is written (T, no Z), or throws BadInput naming it as `what`.
std::string check_utc_date(std::string text, const std::string& what);

std::vector<TrialSummary> list_trials(const Database& db, const TrialFilter& filter = {});
// A trial's start document as it was written (catalog ids, fill, metadata, settings, copy
// fields). Throws BadInput for an unknown id.
TrialStart load_trial_start(const Database& db, std::int64_t id);
// What a copy of a trial keeps beside its rows (a siloflux export carries it): the start as
// stored, with its time and version; the balance by model and serial (its id is this
// database's); the stop, if the trial has one; the exclusion, if any.
struct TrialBalance {
    std::string model, serial;
    std::optional<double> capacity_g, readability_g;
};
struct TrialExclusion {
    std::string reason, created_utc;
};
struct TrialDocuments {
    std::string uid;
    TrialStart start;  // created_utc and recorded_version filled
    std::optional<TrialBalance> balance;
    std::optional<TrialStop> stop;  // none: still being recorded, or cut off without a stop
    std::optional<TrialExclusion> exclusion;
};
TrialDocuments load_trial_documents(const Database& db, std::int64_t id);
// The siloflux version that recorded the trial.
std::string trial_version(const Database& db, std::int64_t id);
// The trial with this uid, if this database has it.
std::optional<std::int64_t> trial_id_of_uid(const Database& db, const std::string& uid);
// The trials whose imported bytes had this SHA-256 (TrialStart::source_digest), oldest first.
std::vector<std::int64_t> trials_with_digest(const Database& db, const std::string& digest);
// By integer id or uid. Throws BadInput naming the id when there is no such trial.
TrialSummary find_trial(const Database& db, const std::string& id_or_uid);

// Exclusions keep the trial and its data; they only leave it out of campaigns. `created_utc`:
// when it was made (empty: now; a copy keeps the original's).
void exclude_trial(Database& db, std::int64_t id, const std::string& reason,
                   const std::string& created_utc = {});
void include_trial(Database& db, std::int64_t id);
// Deletes a trial and everything recorded with it. Refuses one that is being recorded.
void delete_trial(Database& db, std::int64_t id);

struct PlanEntry {
    std::int64_t grain_id = 0, aperture_id = 0;
    std::string grain, aperture;
    double d_mm = 0, D_mm = 0;
    int repeats = 3;
};
// Adds or updates a grain x aperture pair of the plan.
void set_plan(Database& db, std::int64_t grain_id, std::int64_t aperture_id, int repeats);
// The same for several apertures, in one transaction: all or none.
void set_plan(Database& db, std::int64_t grain_id, const std::vector<std::int64_t>& aperture_ids,
              int repeats);
// A simulated campaign's case (scenario_json's campaign and case) run by one engine (`source`:
// simulation for the mini-DEM, liggghts): its complete, counted trial with the DEM's record, if any
// (`done`), and the other complete, counted trials of the case
// (`partial`: a run cut off between the trial and its DEM record, or recorded again).
struct CaseTrials {
    std::optional<std::int64_t> done;
    std::vector<std::int64_t> partial;
};
CaseTrials campaign_case_trials(const Database& db, TrialSource source, const std::string& campaign,
                                const std::string& case_key);
std::vector<PlanEntry> list_plan(const Database& db);

struct SampleSeries {
    std::vector<double> t_s, value;
    std::vector<std::uint8_t> unit_id;  // index into units, per sample
    std::vector<std::string> units;     // the distinct units, in order of appearance
    std::vector<bool> stable;
    const std::string& unit(std::size_t i) const { return units[unit_id[i]]; }
    std::size_t size() const { return t_s.size(); }
};
SampleSeries load_samples(const Database& db, std::int64_t trial_id);
// The samples and the last seq read in one transaction, so that they agree while a recorder
// adds rows (the dashboard's plot, then its live stream from that seq).
struct SampleSnapshot {
    SampleSeries samples;
    std::optional<std::int64_t> last_seq;  // none: no sample yet
};
SampleSnapshot load_samples_snapshot(Database& db, std::int64_t trial_id);
// The samples of a trial after `after_seq`, in order, at most `limit` (a live stream's poll).
struct StoredSample {
    std::int64_t seq = 0;
    double t_s = 0, value = 0, wall_unix_s = 0;
    std::string unit;
};
std::vector<StoredSample> samples_after(const Database& db, std::int64_t trial_id,
                                        std::int64_t after_seq, std::size_t limit);
// Every line of a trial as it arrived, samples and the other lines, in time order (the samples
// first at equal times): (t_s, raw escaped as stored). What a replay plays.
std::vector<std::pair<double, std::string>> load_trial_lines(const Database& db,
                                                             std::int64_t trial_id);
// Every sample as stored, in order (exports).
std::vector<SampleRow> load_sample_rows(const Database& db, std::int64_t trial_id);
struct RawLineRecord {
    double t_s = 0;
    std::string kind, raw;
};
// The lines that were not readings, in the order they arrived.
std::vector<RawLineRecord> load_raw_lines(const Database& db, std::int64_t trial_id);
// The raw lines (escaped, as stored) of a trial's first `n` samples.
std::vector<std::string> load_sample_raw(const Database& db, std::int64_t trial_id, int n);

std::vector<EventRecord> load_events(const Database& db, std::int64_t trial_id);

}  // namespace siloflux::db
