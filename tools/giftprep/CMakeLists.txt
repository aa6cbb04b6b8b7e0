giftprep_library(giftprep_cli
  SOURCES cli.cc explain.cc export.cc inspect.cc
  PUBLIC_DEPS giftprep_pipeline giftprep_replay
  PRIVATE_DEPS CLI11::CLI11 giftprep_episode giftprep_affordance giftprep_cache
    giftprep_lerobot_export)
target_compile_definitions(giftprep_cli PRIVATE GIFTPREP_VERSION="${PROJECT_VERSION}")

add_executable(giftprep main.cc)
target_compile_options(giftprep PRIVATE ${GIFTPREP_WARNINGS})
target_link_libraries(giftprep PRIVATE giftprep_cli giftprep_stages)
set_target_properties(giftprep PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
