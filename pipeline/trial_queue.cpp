#include "pipeline/trial_queue.hpp"

namespace siloflux::pipeline {

QueuedTrialWriter::QueuedTrialWriter(db::TrialWriter& writer, std::chrono::milliseconds interval)
    : writer_(writer), interval_(interval) {
    thread_ = std::thread([this] { run(); });
}

QueuedTrialWriter::~QueuedTrialWriter() {
    try {
        close();
    } catch (...) {
        // The failure was the caller's to see through check() or close(); the writer's own
        // destructor gives the trial its stop.
    }
}

void QueuedTrialWriter::push(Row row) {
    std::lock_guard lock(mutex_);
    if (failure_) return;  // nothing more is written after a failure (check() reports it)
    queue_.push_back(std::move(row));
}

void QueuedTrialWriter::add_sample(const db::SampleRow& s) { push(s); }

void QueuedTrialWriter::add_raw_line(double t_s, std::string_view kind, std::string_view raw) {
    push(Raw{t_s, std::string(kind), std::string(raw)});
}

void QueuedTrialWriter::add_event(std::optional<double> t_s, std::string_view kind,
                                  std::string_view note) {
    push(Event{t_s, std::string(kind), std::string(note)});
}

void QueuedTrialWriter::commit_soon() {
    {
        std::lock_guard lock(mutex_);
        soon_ = true;
    }
    wake_.notify_one();
}

void QueuedTrialWriter::check() const {
    std::lock_guard lock(mutex_);
    if (failure_) std::rethrow_exception(failure_);
}

void QueuedTrialWriter::close() {
    if (thread_.joinable()) {
        {
            std::lock_guard lock(mutex_);
            stop_ = true;
        }
        wake_.notify_one();
        thread_.join();
    }
    check();
}

db::LockWaits QueuedTrialWriter::lock_waits() const {
    std::lock_guard lock(mutex_);
    return waits_;
}

std::size_t QueuedTrialWriter::queued() const {
    std::lock_guard lock(mutex_);
    return queue_.size();
}

void QueuedTrialWriter::run() {
    // The rows taken from the queue and not yet committed: they stay here while the lock is
    // another process's, and go first into the next batch.
    std::vector<Row> batch;
    auto next = std::chrono::steady_clock::now() + interval_;
    for (;;) {
        bool stopping = false;
        {
            std::unique_lock lock(mutex_);
            wake_.wait_until(lock, next, [this] { return stop_ || soon_; });
            stopping = stop_;
            soon_ = false;
            for (auto& r : queue_) batch.push_back(std::move(r));
            queue_.clear();
        }
        next = std::chrono::steady_clock::now() + interval_;
        try {
            // Patience of one interval: a heartbeat stays at most about two intervals stale.
            if (writer_.try_begin(interval_)) {
                for (auto& row : batch) {
                    if (auto* s = std::get_if<db::SampleRow>(&row))
                        writer_.add_sample(*s);
                    else if (auto* r = std::get_if<Raw>(&row))
                        writer_.add_raw_line(r->t_s, r->kind, r->raw);
                    else if (auto* e = std::get_if<Event>(&row))
                        writer_.add_event(e->t_s, e->kind, e->note);
                }
                writer_.commit();
                batch.clear();
            }
            std::lock_guard lock(mutex_);
            waits_ = writer_.lock_waits();
        } catch (...) {
            std::lock_guard lock(mutex_);
            failure_ = std::current_exception();
            queue_.clear();
            return;
        }
        if (stopping && batch.empty()) return;
    }
}

}  // namespace siloflux::pipeline
