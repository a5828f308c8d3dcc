siloflux_library(sim
  SOURCES analytic_discharge.cpp balance_model.cpp liggghts.cpp dem/silo.cpp dem/silo_config.cpp dem/neighbours.cpp
          dem/forces.cpp dem/thread_plan.cpp dem/integrator.cpp dem/aperture_fields.cpp dem/state.cpp vtk.cpp
  DEPS fmt::fmt nlohmann_json::nlohmann_json ZLIB::ZLIB)  # zlib: the ParaView frames' compression
# The DEM's threads are OpenMP's, and required: without it the thread tests would compare one
# thread with itself (GCC's libgomp comes with the compiler; clang 14 needs libomp-14-dev).
find_package(OpenMP REQUIRED)
target_link_libraries(siloflux_sim PUBLIC OpenMP::OpenMP_CXX)
# The DEM's hot loops (the pair kernel and the force pass in forces.cpp, the neighbour build in
# neighbours.cpp, the drift in integrator.cpp) are computed in vector registers. GCC needs: sqrt
# without errno (it never sees a negative argument there), no trapping floating point (the
# loop's selects compute both cases; nothing here enables traps) and a cost model that accepts a
# loop with gathers. None of them changes a computed value.
target_compile_options(siloflux_sim PRIVATE -fno-math-errno -fno-trapping-math)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  set_source_files_properties(dem/forces.cpp dem/neighbours.cpp dem/integrator.cpp
    PROPERTIES COMPILE_OPTIONS -fvect-cost-model=dynamic)
endif()
siloflux_numeric_room(siloflux_sim)
