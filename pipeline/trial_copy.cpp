#include "pipeline/trial_copy.hpp"

namespace siloflux::pipeline {

std::optional<std::int64_t> mark_copy(db::Database& d, db::TrialStart& copy, db::CopyKind kind,
                                      const CopiedTrial& original, double speed) {
    copy.copy_kind = kind;
    copy.copy_of_uid = original.copy_of_uid.empty() ? original.uid : original.copy_of_uid;
    copy.time_scale = speed * original.time_scale.value_or(1.0);
    copy.parent_trial_id.reset();
    if (original.uid.empty()) return std::nullopt;
    const auto id = db::trial_id_of_uid(d, original.uid);
    if (!id) return std::nullopt;
    const auto o = db::load_trial_start(d, *id);
    // What the caller was told of the original (an export's fields) stands; what it was not
    // told comes from the original here.
    if (original.copy_of_uid.empty() && !o.copy_of_uid.empty()) copy.copy_of_uid = o.copy_of_uid;
    if (!original.time_scale) copy.time_scale = speed * o.time_scale.value_or(1.0);
    copy.parent_trial_id = *id;
    if (!copy.grain_id) copy.grain_id = o.grain_id;
    if (!copy.aperture_id) copy.aperture_id = o.aperture_id;
    if (!copy.silo_id) copy.silo_id = o.silo_id;
    if (!copy.fill_kg) copy.fill_kg = o.fill_kg;
    return id;
}

}  // namespace siloflux::pipeline
