# libFuzzer targets (clang 14; see scripts/fuzz.sh). Every other target of this build is
# compiled with -fsanitize=fuzzer-no-link and the sanitizers in SILOFLUX_SANITIZE.
function(siloflux_fuzzer name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ${ARGN})
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR}/generated)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  siloflux_set_warnings(${name})
endfunction()

siloflux_fuzzer(fuzz_line siloflux::daq)
siloflux_fuzzer(fuzz_capture siloflux::daq)
siloflux_fuzzer(fuzz_csv siloflux::daq)
siloflux_fuzzer(fuzz_scenario siloflux::pipeline)
