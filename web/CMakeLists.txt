# The dashboard's front end (docs/dashboard.md): web/src and uPlot from npm (web/node_modules,
# installed by scripts/setup.sh with `npm ci`) copied to share/siloflux/web beside bin/, where
# `siloflux serve` finds it.
set(web_out ${PROJECT_BINARY_DIR}/share/siloflux/web)
set(uplot_dist ${CMAKE_CURRENT_SOURCE_DIR}/node_modules/uplot/dist)
if(NOT EXISTS ${uplot_dist}/uPlot.iife.min.js)
  message(FATAL_ERROR "web/node_modules/uplot is missing: run scripts/setup.sh (it runs `npm ci` in web/), "
                      "or configure with -DSILOFLUX_WEB=OFF to build without the dashboard")
endif()
file(GLOB web_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*)
set(web_stamp ${PROJECT_BINARY_DIR}/web.stamp)
add_custom_command(
  OUTPUT ${web_stamp}
  COMMAND ${CMAKE_COMMAND} -E rm -rf ${web_out}
  COMMAND ${CMAKE_COMMAND} -E copy_directory ${CMAKE_CURRENT_SOURCE_DIR}/src ${web_out}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${web_out}/vendor
  COMMAND ${CMAKE_COMMAND} -E copy ${uplot_dist}/uPlot.iife.min.js ${uplot_dist}/uPlot.min.css
          ${CMAKE_CURRENT_SOURCE_DIR}/node_modules/uplot/LICENSE ${web_out}/vendor/
  COMMAND ${CMAKE_COMMAND} -E touch ${web_stamp}
  DEPENDS ${web_sources} ${uplot_dist}/uPlot.iife.min.js ${uplot_dist}/uPlot.min.css
  COMMENT "Copying the dashboard's files to ${web_out}")
add_custom_target(siloflux_web ALL DEPENDS ${web_stamp})
