# The command line: one cmd_*.cpp per command group, each parsing its flags and calling a room.
# Everything but main() is a library, so that tests can drive the commands in-process.
add_library(siloflux_app STATIC cli.cpp cmd_acquire.cpp cmd_db.cpp cmd_demo.cpp cmd_report.cpp
  cmd_dem.cpp cmd_simulate.cpp cmd_import.cpp cmd_liggghts.cpp cmd_serve.cpp)
target_link_libraries(siloflux_app PUBLIC siloflux::pipeline siloflux::serve siloflux::report
  siloflux::daq siloflux::db siloflux::analysis siloflux::sim
  CLI11::CLI11 spdlog::spdlog nlohmann_json::nlohmann_json)
target_include_directories(siloflux_app PUBLIC ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR}/generated)
siloflux_set_warnings(siloflux_app)

add_executable(siloflux main.cpp)
target_link_libraries(siloflux PRIVATE siloflux_app)
siloflux_set_warnings(siloflux)
