siloflux_library(analysis SOURCES flux_fit.cpp DEPS fmt::fmt Eigen3::Eigen)
