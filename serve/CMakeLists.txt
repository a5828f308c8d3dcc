# The dashboard's HTTP server (Boost.Beast) and its read-only API.
siloflux_library(serve SOURCES http_server.cpp api.cpp access.cpp
  DEPS siloflux::pipeline siloflux::db siloflux::analysis fmt::fmt Boost::headers
       nlohmann_json::nlohmann_json Threads::Threads)
