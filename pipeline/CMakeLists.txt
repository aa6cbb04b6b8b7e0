giftprep_embed(config_schema_cc kGiftprepConfigSchema schemas/config/giftprep.schema.json)

giftprep_library(giftprep_pipeline
  SOURCES
    engine.cc format.cc fs.cc hash.cc index.cc isolation.cc json_file.cc lock.cc manifest.cc options.cc
    parallel.cc
    progress.cc registry.cc run_log.cc selection.cc half.cc stage.cc tensor_file.cc workspace.cc
    yaml_schema.cc ${config_schema_cc}
  PUBLIC_DEPS nlohmann_json::nlohmann_json yaml-cpp Threads::Threads
  PRIVATE_DEPS PkgConfig::XXHASH simdjson::simdjson)
