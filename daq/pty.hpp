// A pseudo-terminal pair for the simulated balance: the balance holds the master side, and a
// client (siloflux acquire, or any serial tool) opens the slave path like a serial port.
#pragma once

#include <string>

#include "daq/unique_fd.hpp"

namespace siloflux::daq {

class PseudoTerminal {
  public:
    // Opens a master/slave pair in raw mode. Throws std::runtime_error.
    PseudoTerminal();
    PseudoTerminal(const PseudoTerminal&) = delete;
    PseudoTerminal& operator=(const PseudoTerminal&) = delete;

    int master_fd() const { return master_.get(); }          // non-blocking
    const std::string& slave_path() const { return path_; }  // e.g. /dev/pts/3

  private:
    UniqueFd master_;
    UniqueFd held_slave_;  // kept open so that the master never sees a hang-up between clients
    std::string path_;
};

}  // namespace siloflux::daq
