#include "pipeline/line_recorder.hpp"

#include "analysis/tare.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

namespace siloflux::pipeline {

std::optional<double> LineRecorder::record(double t_s, const std::string& bytes,
                                           const daq::ohaus::ParsedLine& p) {
    using daq::ohaus::LineKind;
    std::string raw = daq::ohaus::escape_raw(bytes);
    switch (p.kind) {
        case LineKind::weight: {
            end_load_state(t_s);
            const auto& w = *p.weight;
            writer_.add_sample({samples, t_s, wall0_ + t_s, w.value, w.unit, w.stable, raw});
            ++samples;
            if (w.unit != last_unit_) {
                writer_.add_event(t_s, "unit_change", fmt::format("{} -> {}", last_unit_, w.unit));
                ++events;
                last_unit_ = w.unit;
            }
            const auto grams = daq::ohaus::to_grams(w.value, w.unit);
            if (grams) check_tare(t_s, *grams, w.legend);
            return grams;
        }
        case LineKind::header:
            writer_.add_raw_line(t_s, "header", raw);
            ++header_lines;
            return std::nullopt;
        case LineKind::ok:
        case LineKind::error:
            writer_.add_raw_line(t_s, daq::ohaus::to_string(p.kind), raw);
            return std::nullopt;
        case LineKind::empty:
            return std::nullopt;
        case LineKind::overload:
        case LineKind::underload: {
            // An event where the run starts (and one where a reading comes back), the lines
            // kept raw: a gap in the readings, never a reading.
            const bool over = p.kind == LineKind::overload;
            writer_.add_raw_line(t_s, daq::ohaus::to_string(p.kind), raw);
            ++(over ? overload_lines : underload_lines);
            if (state_ != p.kind) {
                end_load_state(t_s);
                writer_.add_event(
                    t_s, over ? "overload" : "underload",
                    fmt::format("the balance printed '{}': {}; no readings until it comes back",
                                p.text,
                                over ? "the load is over its capacity"
                                     : "the pan is lifted, or the load under its zero range"));
                ++events;
                state_ = p.kind;
                state_since_s_ = t_s;
                state_lines_ = 0;
            }
            ++state_lines_;
            return std::nullopt;
        }
        default:
            writer_.add_raw_line(t_s, "unknown", raw);
            ++bad_lines;
            return std::nullopt;
    }
}

void LineRecorder::end_load_state(double t_s) {
    using daq::ohaus::LineKind;
    if (state_ != LineKind::overload && state_ != LineKind::underload) return;
    writer_.add_event(t_s, state_ == LineKind::overload ? "overload_ended" : "underload_ended",
                      fmt::format("readings again after {:.1f} s ({} line{})", t_s - state_since_s_,
                                  state_lines_, state_lines_ == 1 ? "" : "s"));
    ++events;
    state_ = LineKind::weight;
}

void LineRecorder::check_tare(double t_s, double grams, const std::string& legend) {
    // 0.01 g: the EX602's readability, the least noise a reading has. The noise is the last
    // twenty readings' (analysis/tare.hpp: the same rule the analysis stitches by).
    if (recent_g_.size() >= 5) {
        const std::vector<double> window(recent_g_.begin(), recent_g_.end());
        const double sigma = analysis::reading_noise(window, 0.01);
        const double before = recent_g_.back();
        if (analysis::is_tare_step(before, grams, sigma)) {
            writer_.add_event(
                t_s, "tare_step",
                fmt::format(
                    "the reading fell from {:.2f} g to {:.2f} g at once ({:.0f} times its "
                    "noise), which no flow does: a tare or zero on the balance{}, or the "
                    "container lifted; the analysis stitches M(t) across it",
                    before, grams, (before - grams) / sigma,
                    legend.empty() ? "" : fmt::format(" (its lines now say '{}')", legend)));
            ++events;
            recent_g_.clear();  // the noise again from the new level
        }
    }
    recent_g_.push_back(grams);
    if (recent_g_.size() > 20) recent_g_.pop_front();
}

int copy_trial_events(const std::vector<db::EventRecord>& events, db::TrialSink& sink,
                      double time_scale) {
    static const char* own[] = {
        "recording_started", "recording_ended", "database_waits", "recovered",       "unit_change",
        "overload",          "overload_ended",  "underload",      "underload_ended", "tare_step"};
    int n = 0;
    for (const auto& e : events) {
        if (std::find(std::begin(own), std::end(own), e.kind) != std::end(own)) continue;
        std::optional<double> t;
        if (e.t_s) t = *e.t_s / time_scale;
        sink.add_event(t, e.kind, e.note);  // verbatim: the copy's own fields say what it copies
        ++n;
    }
    return n;
}

struct CaptureFile::Impl {
    std::FILE* f = nullptr;
    std::string path;
    ~Impl() {
        if (f) std::fclose(f);
    }
};

CaptureFile::CaptureFile(const std::string& path, const std::string& header)
    : impl_(std::make_shared<Impl>()) {
    impl_->path = path;
    impl_->f = std::fopen(path.c_str(), "wx");  // never overwrite a capture
    if (!impl_->f)
        throw std::runtime_error(
            fmt::format("cannot create the capture {} (it must not exist yet)", path));
    std::fprintf(impl_->f, "# siloflux capture 1 %s\n", header.c_str());
}

void CaptureFile::put(char kind, double t_s, const std::string& text) {
    if (std::fprintf(impl_->f, "%c %.6f %s\n", kind, t_s, text.c_str()) < 0)
        throw std::runtime_error(fmt::format("writing the capture {} failed", impl_->path));
}

void CaptureFile::flush() { std::fflush(impl_->f); }

}  // namespace siloflux::pipeline
