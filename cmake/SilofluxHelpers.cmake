# siloflux_library(NAME SOURCES ... DEPS ...): one static library per room, with the alias
# siloflux::NAME, C++20 and the project's warnings set on the target (never globally).
function(siloflux_set_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
    -Wno-sign-conversion)
  if(SILOFLUX_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

# Under sanitizers (scripts/sanitize.sh) everything is built at -O0, which compiles instrumented
# template code (CLI11, nlohmann-json, Asio) in about half the time of -O1 (measured on
# apps/cmd_db.cpp: 83 s against 180 s); the numeric rooms, whose tests are long computations,
# get SILOFLUX_NUMERIC_OPT on top (e.g. -O2).
set(SILOFLUX_NUMERIC_OPT "" CACHE STRING "Extra optimisation flags for analysis/ and sim/ (sanitizer builds)")
function(siloflux_numeric_room target)
  if(SILOFLUX_NUMERIC_OPT)
    separate_arguments(opt UNIX_COMMAND "${SILOFLUX_NUMERIC_OPT}")
    target_compile_options(${target} PRIVATE ${opt})
  endif()
endfunction()

function(siloflux_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  add_library(siloflux_${name} STATIC ${ARG_SOURCES})
  add_library(siloflux::${name} ALIAS siloflux_${name})
  target_compile_features(siloflux_${name} PUBLIC cxx_std_20)
  target_include_directories(siloflux_${name} PUBLIC ${PROJECT_SOURCE_DIR}
    ${PROJECT_BINARY_DIR}/generated)
  target_link_libraries(siloflux_${name} PUBLIC ${ARG_DEPS})
  siloflux_set_warnings(siloflux_${name})
endfunction()

configure_file(${PROJECT_SOURCE_DIR}/cmake/config.hpp.in ${PROJECT_BINARY_DIR}/generated/config.hpp)
