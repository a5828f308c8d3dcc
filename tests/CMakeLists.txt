find_package(Catch2 2 REQUIRED)
include(Catch)

add_library(siloflux_test_main OBJECT test_main.cpp)
target_link_libraries(siloflux_test_main PUBLIC Catch2::Catch2)
target_compile_features(siloflux_test_main PUBLIC cxx_std_20)

# Everything the suite runs, and nothing else (no benchmarks): scripts/sanitize.sh builds this.
add_custom_target(siloflux_tests)
add_dependencies(siloflux_tests siloflux)
if(SILOFLUX_WEB)
  add_dependencies(siloflux_tests siloflux_web)
endif()

# siloflux_test(NAME SOURCES... DEPS...): one Catch2 executable, each TEST_CASE a CTest test.
# SERIAL: its tests measure real-time latency (pty times within 20 ms) and run with no other test
# beside them: on a loaded machine a line can be stamped 50 ms late (seen in CI: replay --to-pty).
function(siloflux_test name)
  cmake_parse_arguments(ARG "SERIAL" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  add_dependencies(siloflux_tests ${name})
  target_link_libraries(${name} PRIVATE siloflux_test_main Catch2::Catch2 ${ARG_DEPS})
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR}/generated)
  target_compile_definitions(${name} PRIVATE SILOFLUX_BIN="$<TARGET_FILE:siloflux>")
  siloflux_set_warnings(${name})
  # A test that drives the siloflux binary (through process.cpp) checks the binary under the
  # sanitizers; its own code (spawning, reading output) is left uninstrumented there, which
  # halves its compile time in the sanitizer build.
  if(SILOFLUX_SANITIZE AND "process.cpp" IN_LIST ARG_SOURCES)
    target_compile_options(${name} PRIVATE -fno-sanitize=all)
  endif()
  # The binary it drives is sanitized: a test that must preload a library into it (libfaketime)
  # cannot (the sanitizer's runtime must come first) and says it is skipped.
  if(SILOFLUX_SANITIZE)
    target_compile_definitions(${name} PRIVATE SILOFLUX_SANITIZED_BINARY=1)
  endif()
  # A hang still fails, after 20 minutes: the DEM tests can take minutes on a loaded machine.
  set(serial FALSE)
  if(ARG_SERIAL)
    set(serial TRUE)
  endif()
  # A test that cannot run here prints SILOFLUX-SKIPPED (tests/skip.hpp): CTest shows it skipped.
  # The DEM's OpenMP threads sleep at a barrier instead of spinning (GOMP's default spins first):
  # with two tests on two cores, a spinning thread takes the time slice its partner (or the other
  # test) needs, and a 200-grain fill on two threads took 21 s instead of 3 s beside a LIGGGHTS
  # run. Results do not depend on it; the DEM's own default is left for the machines it runs on.
  # --warn NoTests: a test whose name CTest cut (at a ';' or a line break) selects no test case,
  # which would pass without running; it fails instead.
  catch_discover_tests(${name} TEST_PREFIX "${name}: " EXTRA_ARGS --warn NoTests
    PROPERTIES TIMEOUT 1200 RUN_SERIAL ${serial}
    SKIP_REGULAR_EXPRESSION "SILOFLUX-SKIPPED" ENVIRONMENT "OMP_WAIT_POLICY=passive")
endfunction()

siloflux_test(test_protocol SOURCES test_protocol.cpp DEPS siloflux::daq)
siloflux_test(test_simulated_balance SOURCES test_simulated_balance.cpp DEPS siloflux::daq siloflux::sim)
siloflux_test(test_driver SOURCES test_driver.cpp DEPS siloflux::daq siloflux::sim)
siloflux_test(test_line_probe SOURCES test_line_probe.cpp DEPS siloflux::daq siloflux::sim)
siloflux_test(test_power_cut SOURCES test_power_cut.cpp power_cut_vfs.cpp DEPS siloflux::pipeline siloflux::sim)
siloflux_test(test_analysis SOURCES test_analysis.cpp DEPS siloflux::analysis)
siloflux_test(test_db SOURCES test_db.cpp DEPS siloflux::db)
siloflux_test(test_sync SOURCES test_sync.cpp DEPS siloflux::db)
siloflux_test(test_campaign SOURCES test_campaign.cpp DEPS siloflux::analysis)
siloflux_test(test_dem SOURCES test_dem.cpp DEPS siloflux::sim)
# The identity test again under a thread limit of one: the runtime then gives the silo fewer threads
# than it asks for, and the ranges of the missing threads must not go undone (they did: the fill
# never finished).
add_test(NAME "test_dem: same seed, under OMP_THREAD_LIMIT=1" COMMAND test_dem "same seed*")
set_tests_properties("test_dem: same seed, under OMP_THREAD_LIMIT=1" PROPERTIES
  ENVIRONMENT "OMP_THREAD_LIMIT=1;OMP_WAIT_POLICY=passive" TIMEOUT 1200)
siloflux_test(test_cli SOURCES test_cli.cpp process.cpp DEPS siloflux::db siloflux::analysis
  siloflux::daq nlohmann_json::nlohmann_json)
add_dependencies(test_cli siloflux)
siloflux_test(test_report SOURCES test_report.cpp process.cpp DEPS siloflux::pipeline siloflux::db siloflux::analysis ZLIB::ZLIB
  nlohmann_json::nlohmann_json)
add_dependencies(test_report siloflux)
siloflux_test(test_replay_import SERIAL SOURCES test_replay_import.cpp process.cpp DEPS siloflux::db siloflux::daq
  nlohmann_json::nlohmann_json)
add_dependencies(test_replay_import siloflux)
target_compile_definitions(test_replay_import PRIVATE SILOFLUX_TESTS_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
siloflux_test(test_copies SOURCES test_copies.cpp process.cpp DEPS siloflux::pipeline)
siloflux_test(test_pipeline SERIAL SOURCES test_pipeline.cpp DEPS siloflux_app)
siloflux_test(test_sim_campaign SOURCES test_sim_campaign.cpp process.cpp DEPS siloflux::db nlohmann_json::nlohmann_json)
add_dependencies(test_sim_campaign siloflux)
siloflux_test(test_rigs SOURCES test_rigs.cpp process.cpp DEPS siloflux::db nlohmann_json::nlohmann_json)
add_dependencies(test_rigs siloflux)
siloflux_test(test_shared_db SOURCES test_shared_db.cpp process.cpp DEPS fmt::fmt)
add_dependencies(test_shared_db siloflux)
siloflux_test(test_liggghts SOURCES test_liggghts.cpp process.cpp DEPS siloflux_app)
target_compile_definitions(test_liggghts PRIVATE SILOFLUX_TESTS_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
siloflux_test(test_vtk SOURCES test_vtk.cpp process.cpp DEPS siloflux::sim nlohmann_json::nlohmann_json)
siloflux_test(test_packing SOURCES test_packing.cpp process.cpp DEPS siloflux::pipeline
  nlohmann_json::nlohmann_json)
add_dependencies(test_packing siloflux)
target_compile_definitions(test_vtk PRIVATE SILOFLUX_TESTS_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
target_compile_definitions(test_packing PRIVATE SILOFLUX_TESTS_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
add_dependencies(test_vtk siloflux)
add_dependencies(test_liggghts siloflux)
siloflux_test(test_serve SOURCES test_serve.cpp process.cpp DEPS siloflux::db siloflux::report
  nlohmann_json::nlohmann_json)
add_dependencies(test_serve siloflux)

# The live line's running flux, printed for tests/web/running.test.mjs (below).
add_executable(running_flux_probe running_flux_probe.cpp)
target_link_libraries(running_flux_probe PRIVATE siloflux::analysis fmt::fmt)
siloflux_set_warnings(running_flux_probe)
add_dependencies(siloflux_tests running_flux_probe)
# The report's numbers, printed for tests/web/numbers.test.mjs (below).
add_executable(numbers_probe numbers_probe.cpp)
target_link_libraries(numbers_probe PRIVATE siloflux::report fmt::fmt)
siloflux_set_warnings(numbers_probe)
add_dependencies(siloflux_tests numbers_probe)

# The dashboard in a real browser (Debian's chromium, playwright-core from web/node_modules).
# Required wherever the dashboard is built, so that a missing browser fails the build instead
# of skipping the test.
if(SILOFLUX_WEB)
  find_program(SILOFLUX_NODE node)
  find_program(SILOFLUX_CHROMIUM chromium)
  if(NOT SILOFLUX_NODE OR NOT SILOFLUX_CHROMIUM OR NOT EXISTS ${PROJECT_SOURCE_DIR}/web/node_modules/playwright-core)
    message(FATAL_ERROR "the browser tests need node, chromium and web/node_modules/playwright-core: run "
                        "scripts/setup.sh (or configure with -DSILOFLUX_WEB=OFF)")
  endif()
  add_test(NAME dashboard_in_chromium
    COMMAND ${SILOFLUX_NODE} ${PROJECT_SOURCE_DIR}/tests/web/dashboard.test.mjs $<TARGET_FILE:siloflux>)
  # The dashboard's running flux is the terminal's: the same readings through both.
  add_test(NAME dashboard_running_flux_is_the_terminals
    COMMAND ${SILOFLUX_NODE} ${PROJECT_SOURCE_DIR}/tests/web/running.test.mjs $<TARGET_FILE:running_flux_probe>)
  # The dashboard writes a value with its error as the report does.
  add_test(NAME dashboard_numbers_are_the_reports
    COMMAND ${SILOFLUX_NODE} ${PROJECT_SOURCE_DIR}/tests/web/numbers.test.mjs $<TARGET_FILE:numbers_probe>)
  set_tests_properties(dashboard_in_chromium PROPERTIES RUN_SERIAL TRUE TIMEOUT 300
    ENVIRONMENT "CHROMIUM=${SILOFLUX_CHROMIUM}")
endif()

# The rooms' boundaries (docs/architecture.md): no include crosses one.
add_test(NAME rooms_keep_their_boundaries COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/rooms.sh ${PROJECT_SOURCE_DIR})

# CTest splits a discovered test's name at ';': such a Catch2 test would never run. Names split
# over lines in the source are joined first (three such tests ran nothing until this looked).
add_test(NAME test_names_have_no_semicolons
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/test_names.sh ${PROJECT_SOURCE_DIR})

# The benches' options: a bad value refused by name, exit status 2, before anything runs.
add_test(NAME bench_options_refused COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/bench_options.sh
  $<TARGET_FILE_DIR:bench_liggghts>)
