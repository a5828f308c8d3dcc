// libFuzzer target: scenario and campaign files (`simulate --scenario`, `--campaign`,
// `liggghts export`) on arbitrary text. Bad JSON or a bad key or value is a pipeline::BadInput; a
// scenario that passes validation must give a deck.
#include <nlohmann/json.hpp>

#include <cstddef>
#include <cstdint>
#include <string>

#include "pipeline/dem_runner.hpp"
#include "pipeline/errors.hpp"
#include "pipeline/liggghts.hpp"
#include "pipeline/sim_campaign.hpp"

using namespace siloflux::pipeline;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    auto j = nlohmann::json::parse(data, data + size, nullptr, false);
    if (j.is_discarded()) return 0;  // the CLI reports the parse error itself
    try {
        DemArgs a;
        a.from_json(j, "fuzz");
        a.config();
        // A huge but valid grain count would make the deck's size the fuzzer's problem.
        if (a.config().grains <= 100000) (void)make_liggghts_deck(a, 1.0);
    } catch (const BadInput&) {
    }
    try {
        (void)SimCampaign::parse(j, "fuzz");
    } catch (const BadInput&) {
    }
    return 0;
}
