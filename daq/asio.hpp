// The one header through which siloflux includes Boost.Asio.
#pragma once

// Boost 1.74's Asio uses std::exchange in awaitable.hpp without including <utility>, which
// GCC 12's libstdc++ no longer pulls in transitively under C++20. Include it first.
#include <utility>

#include <boost/asio/io_context.hpp>
#include <boost/asio/serial_port.hpp>
