# Benchmarks: print figures and ratios against a baseline run in the same invocation.
# Not tests: run them by hand (see bench/README.md).
add_executable(bench_db_insert db_insert.cpp)
target_link_libraries(bench_db_insert PRIVATE siloflux::db SQLite::SQLite3 fmt::fmt)
siloflux_set_warnings(bench_db_insert)

add_executable(bench_campaign campaign_analysis.cpp)
target_link_libraries(bench_campaign PRIVATE siloflux_app)
target_include_directories(bench_campaign PRIVATE ${PROJECT_SOURCE_DIR})
siloflux_set_warnings(bench_campaign)

add_executable(bench_liggghts liggghts_compare.cpp)
target_link_libraries(bench_liggghts PRIVATE siloflux_app)
target_include_directories(bench_liggghts PRIVATE ${PROJECT_SOURCE_DIR})
siloflux_set_warnings(bench_liggghts)

add_executable(bench_dem_threads dem_threads.cpp)
target_link_libraries(bench_dem_threads PRIVATE siloflux::sim fmt::fmt)
target_include_directories(bench_dem_threads PRIVATE ${PROJECT_SOURCE_DIR})
siloflux_set_warnings(bench_dem_threads)
