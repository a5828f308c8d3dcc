// The pipeline's own error: a bad input (a scenario, a campaign file, a deck, a filter, a window)
// found after parsing, naming the value at fault. The CLI maps it to exit code 2.
#pragma once

#include <stdexcept>

#include "core/errors.hpp"

namespace siloflux::pipeline {

class BadInput : public InputError {
  public:
    using InputError::InputError;
};

}  // namespace siloflux::pipeline
