# Benchmarks: print figures and ratios against a baseline run in the same invocation.
# Not tests: run them by hand (see bench/README.md).
add_executable(bench_db_insert db_insert.cpp)
target_link_libraries(bench_db_insert PRIVATE siloflux::db SQLite::SQLite3 fmt::fmt)
siloflux_set_warnings(bench_db_insert)
