# The figures (PLplot) and the numbers of tables.
siloflux_library(report SOURCES report.cpp numbers.cpp
  DEPS siloflux::pipeline siloflux::db siloflux::analysis fmt::fmt PkgConfig::PLPLOT ZLIB::ZLIB)
