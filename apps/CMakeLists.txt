# Everything but main() is a library, so that benchmarks can run the same code paths.
add_library(siloflux_app STATIC cli.cpp cmd_acquire.cpp cmd_db.cpp cmd_demo.cpp cmd_report.cpp
  acquisition.cpp terminal.cpp trial_analysis.cpp campaign_analysis.cpp report.cpp filter_args.cpp cmd_dem.cpp dem_runner.cpp cmd_simulate.cpp simulation.cpp sim_campaign.cpp liggghts.cpp line_recorder.cpp cmd_import.cpp
  trial_json.cpp http_server.cpp cmd_serve.cpp trial_queue.cpp)
target_link_libraries(siloflux_app PUBLIC siloflux::daq siloflux::db siloflux::analysis siloflux::sim
  CLI11::CLI11 spdlog::spdlog nlohmann_json::nlohmann_json PkgConfig::PLPLOT)
target_include_directories(siloflux_app PUBLIC ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR}/generated)
siloflux_set_warnings(siloflux_app)

add_executable(siloflux main.cpp)
target_link_libraries(siloflux PRIVATE siloflux_app)
siloflux_set_warnings(siloflux)
