// The pipeline's own error: a bad input (a scenario, a campaign file, a deck, a filter, a window)
// found after parsing, naming the value at fault. The CLI maps it to exit code 2.
#pragma once

#include <stdexcept>

namespace siloflux::pipeline {

class BadInput : public std::runtime_error {
  public:
    using std::runtime_error::runtime_error;
};

}  // namespace siloflux::pipeline
