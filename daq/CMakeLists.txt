siloflux_library(daq
  SOURCES ohaus_protocol.cpp serial_port.cpp ohaus_balance.cpp pty.cpp simulated_balance.cpp
          ports.cpp memory_stream.cpp importers.cpp base64.cpp digest.cpp
          uart.cpp line_probe.cpp
  DEPS fmt::fmt Boost::headers Threads::Threads nlohmann_json::nlohmann_json OpenSSL::Crypto)
