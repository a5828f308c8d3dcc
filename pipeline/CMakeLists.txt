# The one data path that bench, simulation, replay and import share: sources into the recorder,
# simulated trials and campaigns, LIGGGHTS runs, trial and campaign analysis.
siloflux_library(pipeline
  SOURCES acquisition.cpp line_recorder.cpp trial_queue.cpp terminal.cpp simulation.cpp
          sim_campaign.cpp dem_runner.cpp packing.cpp liggghts.cpp liggghts_campaign.cpp trial_analysis.cpp campaign_analysis.cpp
          trial_json.cpp filter_args.cpp open_for_reading.cpp dem_record.cpp json_file.cpp trial_copy.cpp trial_import.cpp trial_export.cpp trial_repeat.cpp
  DEPS siloflux::daq siloflux::db siloflux::analysis siloflux::sim fmt::fmt
       nlohmann_json::nlohmann_json Threads::Threads ZLIB::ZLIB)  # zlib: the packings' CRC
