// Numbers as a person reads them in a table, a legend or the terminal.
#pragma once

#include <string>

namespace siloflux::report {

// A value with its standard error, the error to two significant digits and the value to the
// same decimal place: "0.0500030 ± 0.0000023". An error of 0 or not finite is said as such.
std::string value_with_error(double value, double se);
// A number to two significant digits, in fixed notation ("0.0000046").
std::string two_digits(double x);

}  // namespace siloflux::report
