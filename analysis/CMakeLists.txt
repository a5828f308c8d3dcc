siloflux_library(analysis
  SOURCES flux_fit.cpp sample_clock.cpp least_squares.cpp flux_laws.cpp profiles.cpp campaign.cpp live.cpp tare.cpp
  DEPS fmt::fmt Eigen3::Eigen Boost::headers)
siloflux_numeric_room(siloflux_analysis)
