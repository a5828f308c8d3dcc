#include "daq/ports.hpp"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>

namespace siloflux::daq {

namespace fs = std::filesystem;

std::vector<PortInfo> list_ports() {
    std::map<std::string, std::vector<std::string>> ids;
    std::error_code ec;
    if (fs::is_directory("/dev/serial/by-id", ec)) {
        for (const auto& e : fs::directory_iterator("/dev/serial/by-id", ec)) {
            auto target = fs::canonical(e.path(), ec);
            if (!ec) ids[target.string()].push_back(e.path().string());
        }
    }
    std::vector<PortInfo> out;
    if (!fs::is_directory("/sys/class/tty", ec)) return out;
    for (const auto& e : fs::directory_iterator("/sys/class/tty", ec)) {
        auto dev = e.path() / "device";
        if (!fs::exists(dev, ec)) continue;  // virtual consoles, ptys
        std::string name = e.path().filename().string();
        std::string driver;
        auto drv = fs::read_symlink(dev / "driver", ec);
        if (!ec) driver = drv.filename().string();
        if (driver == "serial8250" || driver == "port") {
            // On-board 8250 UARTs are listed even when no chip is there: type 0 means none.
            std::ifstream type(e.path() / "type");
            int t = 0;
            if (!(type >> t) || t == 0) continue;
        }
        PortInfo p;
        p.device = "/dev/" + name;
        p.driver = driver;
        if (auto it = ids.find(p.device); it != ids.end()) p.by_id = it->second;
        out.push_back(std::move(p));
    }
    std::sort(out.begin(), out.end(),
              [](const PortInfo& a, const PortInfo& b) { return a.device < b.device; });
    return out;
}

}  // namespace siloflux::daq
