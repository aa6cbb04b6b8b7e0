# libFuzzer targets over the parsers of outside data (GIFTPREP_FUZZ=ON, clang). One
# <name>_fuzz.cc per target; its seeds are corpus/<name>/. Each target is also a CTest test
# (label "fuzz") that runs a fixed number of inputs from a fixed seed, so CI is reproducible;
# tools/fuzz runs them for longer.
#
# Adding a target: write <name>_fuzz.cc, add seeds under corpus/<name>/, and one line here:
#   giftprep_fuzzer(<name> MAX_LEN <bytes> DEPS <libraries> [EXTRA_SEEDS <folder>...])

set(GIFTPREP_FUZZ_RUNS 2000 CACHE STRING "Inputs each fuzz target runs as a CTest test")
set(GIFTPREP_FUZZ_SEED 1 CACHE STRING "libFuzzer -seed of the CTest runs")
set(fuzz_targets_file ${PROJECT_BINARY_DIR}/fuzz/targets.txt)
file(WRITE ${fuzz_targets_file} "")
add_custom_target(giftprep_fuzz_targets)

# EXTRA_SEEDS: read-only folders of third-party files used as seeds when they exist (never
# copied into corpus/, never written to).
function(giftprep_fuzzer name)
  cmake_parse_arguments(ARG "" "MAX_LEN" "DEPS;EXTRA_SEEDS" ${ARGN})
  set(exe ${name}_fuzz)
  add_executable(${exe} ${name}_fuzz.cc)
  target_compile_options(${exe} PRIVATE ${GIFTPREP_WARNINGS})
  target_link_libraries(${exe} PRIVATE ${ARG_DEPS})
  target_link_options(${exe} PRIVATE -fsanitize=fuzzer)
  giftprep_use_pch(${exe})
  set_target_properties(${exe} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/fuzz)
  add_dependencies(giftprep_fuzz_targets ${exe})
  string(REPLACE ";" ":" extra "${ARG_EXTRA_SEEDS}")
  file(APPEND ${fuzz_targets_file} "${name} ${ARG_MAX_LEN} ${extra}\n")
  add_test(NAME fuzz/${name}
    COMMAND bash ${PROJECT_SOURCE_DIR}/tests/fuzz/run_fuzzer.sh ${PROJECT_BINARY_DIR} ${name}
            -runs=${GIFTPREP_FUZZ_RUNS} -seed=${GIFTPREP_FUZZ_SEED}
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(fuzz/${name} PROPERTIES LABELS fuzz TIMEOUT 300)
endfunction()

set(shared_datasets ${PROJECT_SOURCE_DIR}/../shared/datasets)

giftprep_fuzzer(safetensors MAX_LEN 65536 DEPS giftprep_pipeline)
giftprep_fuzzer(precomputed_teacher MAX_LEN 65536 DEPS giftprep_teacher_features giftprep_pipeline)
giftprep_fuzzer(bddl MAX_LEN 32768 DEPS giftprep_bddl
  EXTRA_SEEDS ${shared_datasets}/libero-bddl)
giftprep_fuzzer(workspace_config MAX_LEN 16384
  DEPS giftprep_ingest giftprep_teacher_features giftprep_pipeline)
giftprep_fuzzer(rgbd_episode MAX_LEN 32768
  DEPS giftprep_ingest giftprep_pipeline opencv_core opencv_imgcodecs nlohmann_json::nlohmann_json)
giftprep_fuzzer(masks MAX_LEN 32768 DEPS giftprep_ingest giftprep_pipeline)
giftprep_fuzzer(frame_names MAX_LEN 256 DEPS giftprep_ingest)
giftprep_fuzzer(teacher_protocol MAX_LEN 65536 DEPS giftprep_teacher_features giftprep_pipeline)
# Each input is read first in a forked checking process (a crash inside libhdf5 must come back
# as an error); the seeds are small files of each layout (make_hdf5_seeds.py).
giftprep_fuzzer(hdf5_source MAX_LEN 16384 DEPS giftprep_hdf5_source giftprep_pipeline)
# RoboCasa365's states.npz and model.xml.gz readers and its ep_meta parser, on one input; the
# seeds are an npz numpy wrote, a gzip file and an ep_meta (make_seeds.py).
giftprep_fuzzer(robocasa_files MAX_LEN 16384 DEPS giftprep_robocasa_files giftprep_hdf5_source
  giftprep_pipeline)
