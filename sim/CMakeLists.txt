siloflux_library(sim SOURCES analytic_discharge.cpp DEPS fmt::fmt)
