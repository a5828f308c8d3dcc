// The two kinds of error every room may raise about what it was given. Each room's own input
// error (daq::BadFile, db::BadInput, pipeline::BadInput, ...) derives from InputError, so the CLI
// maps them all to exit code 2 and the server to 400 in one place, and NotFound (a trial or a
// record asked for by id that is not there) to exit 2 and 404. Any other exception is a fault of
// the machine or the program (exit 1, 500).
#pragma once

#include <stdexcept>

namespace siloflux {

// A value the user gave (a flag, a file, a scenario, a request parameter) that cannot be taken.
// The message names the value and what would be taken instead.
class InputError : public std::runtime_error {
  public:
    using std::runtime_error::runtime_error;
};

// What was asked for by name or id does not exist ("no trial 12 in lab.db").
class NotFound : public InputError {
  public:
    using InputError::InputError;
};

}  // namespace siloflux
