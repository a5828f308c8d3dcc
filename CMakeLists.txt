cmake_minimum_required(VERSION 3.25)
project(siloflux VERSION 0.1.0 LANGUAGES CXX)

set(SILOFLUX_TOP_LEVEL OFF)
if(CMAKE_SOURCE_DIR STREQUAL PROJECT_SOURCE_DIR)
  set(SILOFLUX_TOP_LEVEL ON)
endif()

option(SILOFLUX_BUILD_TESTS "Build the Catch2 test suite" ${SILOFLUX_TOP_LEVEL})
option(SILOFLUX_WERROR "Treat compiler warnings as errors (CI)" OFF)
set(SILOFLUX_SANITIZE "" CACHE STRING "Sanitizers for every target, e.g. address,undefined or thread")
if(SILOFLUX_SANITIZE)
  add_compile_options(-fsanitize=${SILOFLUX_SANITIZE} -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${SILOFLUX_SANITIZE})
endif()

set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

find_package(Threads REQUIRED)
find_package(Boost 1.74 REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(SQLiteCpp REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(fmt REQUIRED)
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
# PLplot through pkg-config: Debian's plplotConfig.cmake also imports the Tcl, Ada, Qt ...
# bindings, whose libraries libplplot-dev does not pull in.
find_package(PkgConfig REQUIRED)
pkg_check_modules(PLPLOT REQUIRED IMPORTED_TARGET plplot)

include(cmake/SilofluxHelpers.cmake)

add_subdirectory(daq)
add_subdirectory(db)
add_subdirectory(analysis)
add_subdirectory(sim)
add_subdirectory(apps)
add_subdirectory(bench)

if(SILOFLUX_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
