siloflux_library(db SOURCES database.cpp schema.cpp trials.cpp catalog.cpp analyses.cpp
  pictures.cpp merge.cpp
  DEPS SQLiteCpp SQLite::SQLite3 fmt::fmt nlohmann_json::nlohmann_json)
