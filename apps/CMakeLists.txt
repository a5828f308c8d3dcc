add_executable(siloflux main.cpp cmd_acquire.cpp cmd_db.cpp cmd_demo.cpp acquisition.cpp
  terminal.cpp trial_analysis.cpp)
target_link_libraries(siloflux PRIVATE siloflux::daq siloflux::db siloflux::analysis siloflux::sim
  CLI11::CLI11 spdlog::spdlog nlohmann_json::nlohmann_json)
target_include_directories(siloflux PRIVATE ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR}/generated)
siloflux_set_warnings(siloflux)
