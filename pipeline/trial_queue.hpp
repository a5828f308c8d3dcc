// A queue in front of a TrialWriter, committed by a thread of its own: the recorder that reads
// the balance's port hands it rows and never waits on SQLite. Only this thread meets another
// process's write lock (two rigs on one lab database, a long import); a commit that waits is
// late, never lossy: its rows stay queued and go in with the next commit that gets the lock.
// The write lock is held only while a batch is written (BEGIN IMMEDIATE ... COMMIT), never
// across the commit interval.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <variant>
#include <vector>

#include "db/trials.hpp"

namespace siloflux::pipeline {

class QueuedTrialWriter final : public db::TrialSink {
  public:
    // Starts the committing thread. `writer` must have been made with a commit interval longer
    // than any trial (the queue decides when to commit); it belongs to the thread until close().
    QueuedTrialWriter(db::TrialWriter& writer, std::chrono::milliseconds interval);
    // close() if it was not called; never throws.
    ~QueuedTrialWriter() override;
    QueuedTrialWriter(const QueuedTrialWriter&) = delete;
    QueuedTrialWriter& operator=(const QueuedTrialWriter&) = delete;

    // These never wait on the database.
    void add_sample(const db::SampleRow& s) override;
    void add_raw_line(double t_s, std::string_view kind, std::string_view raw) override;
    void add_event(std::optional<double> t_s, std::string_view kind,
                   std::string_view note = {}) override;
    // Asks for a commit now rather than at the end of the interval (an event that should be on
    // disk at once, such as a disconnect).
    void commit_soon();
    // Rethrows the committing thread's failure (a full disk, a damaged file), if it failed.
    // The rows queued after the failure are not written.
    void check() const;
    // Commits everything queued (waiting for the lock as long as it takes), stops the thread
    // and rethrows its failure, if any. Afterwards the writer is the caller's again.
    void close();

    // Commits that waited for another process's lock, and rows queued now.
    db::LockWaits lock_waits() const;
    std::size_t queued() const;

  private:
    struct Raw {
        double t_s;
        std::string kind, raw;
    };
    struct Event {
        std::optional<double> t_s;
        std::string kind, note;
    };
    using Row = std::variant<db::SampleRow, Raw, Event>;
    void run();
    void push(Row row);

    db::TrialWriter& writer_;
    std::chrono::milliseconds interval_;
    mutable std::mutex mutex_;
    std::condition_variable wake_;
    std::vector<Row> queue_;
    bool soon_ = false, stop_ = false;
    std::exception_ptr failure_;
    db::LockWaits waits_;  // a copy of the writer's, under mutex_
    std::thread thread_;
};

}  // namespace siloflux::pipeline
