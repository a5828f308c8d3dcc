// Serial ports on this machine, for `siloflux ports`.
#pragma once

#include <string>
#include <vector>

namespace siloflux::daq {

struct PortInfo {
    std::string device;              // /dev/ttyUSB0
    std::vector<std::string> by_id;  // /dev/serial/by-id/usb-FTDI_..., stable across replugs
    std::string driver;              // ftdi_sio, cdc_acm, serial8250, ...
};

// USB-serial adapters, ACM devices and on-board UARTs that have hardware behind them
// (from /sys/class/tty), with their /dev/serial/by-id names.
std::vector<PortInfo> list_ports();

}  // namespace siloflux::daq
