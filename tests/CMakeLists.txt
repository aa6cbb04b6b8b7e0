# Test support: test-only stages, the CLI built over them, and process helpers.
giftprep_library(giftprep_test_support
  SOURCES support/test_stages.cc support/process.cc support/toy_workspace.cc
  PUBLIC_DEPS giftprep_pipeline)

add_executable(giftprep-testcli support/testcli_main.cc)
target_link_libraries(giftprep-testcli PRIVATE giftprep_cli giftprep_test_support)
set_target_properties(giftprep-testcli PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})

set(engine_test_deps giftprep_test_support giftprep_pipeline)

giftprep_test(pipeline/hash SOURCES pipeline/hash_test.cc DEPS ${engine_test_deps})
giftprep_test(pipeline/yaml_schema SOURCES pipeline/yaml_schema_test.cc DEPS ${engine_test_deps})
giftprep_test(pipeline/options SOURCES pipeline/options_test.cc DEPS ${engine_test_deps})
giftprep_test(pipeline/selection SOURCES pipeline/selection_test.cc DEPS ${engine_test_deps})
giftprep_test(pipeline/manifest SOURCES pipeline/manifest_test.cc DEPS ${engine_test_deps})
giftprep_test(pipeline/index SOURCES pipeline/index_test.cc DEPS ${engine_test_deps})
giftprep_test(pipeline/progress SOURCES pipeline/progress_test.cc DEPS ${engine_test_deps})
giftprep_test(pipeline/engine SOURCES pipeline/engine_test.cc DEPS ${engine_test_deps})
giftprep_test(pipeline/isolation SOURCES pipeline/isolation_test.cc DEPS ${engine_test_deps})
giftprep_test(pipeline/parallel SOURCES pipeline/parallel_test.cc DEPS ${engine_test_deps})
giftprep_test(pipeline/json_file SOURCES pipeline/json_file_test.cc DEPS ${engine_test_deps})
giftprep_test(pipeline/tensor_file SOURCES pipeline/tensor_file_test.cc DEPS giftprep_pipeline giftprep_test_support)

# End-to-end through the CLI binary: staleness, bad input, crash safety, concurrency.
foreach(t staleness bad_input crash_safety concurrency)
  giftprep_test(tools/cli_${t} SOURCES tools/cli_${t}_test.cc DEPS ${engine_test_deps})
  add_dependencies(test_tools_cli_${t} giftprep-testcli giftprep)
endforeach()

giftprep_test(stages/replay_steps SOURCES stages/replay/replay_steps_test.cc DEPS giftprep_replay)
giftprep_test(stages/replay_bddl SOURCES stages/replay/bddl_test.cc DEPS giftprep_bddl ${engine_test_deps})
find_package(HDF5 REQUIRED COMPONENTS C)
giftprep_test(stages/replay_hdf5_source SOURCES stages/replay/hdf5_source_test.cc DEPS giftprep_hdf5_source hdf5::hdf5 ${engine_test_deps})
giftprep_test(stages/replay_model_loader SOURCES stages/replay/model_loader_test.cc DEPS giftprep_replay hdf5::hdf5 ${engine_test_deps})
giftprep_test(stages/replay_robocasa_meta SOURCES stages/replay/robocasa_meta_test.cc DEPS giftprep_replay ${engine_test_deps})

giftprep_test(tools/explain SOURCES tools/explain_test.cc DEPS giftprep_cli)
giftprep_test(tools/cli_sample_world SOURCES tools/cli_sample_world_test.cc DEPS ${engine_test_deps})
# Stage options refused when the workspace opens, through the real CLI and its stages.
giftprep_test(tools/cli_options SOURCES tools/cli_options_test.cc DEPS ${engine_test_deps})
add_dependencies(test_tools_cli_options giftprep)
add_dependencies(test_tools_cli_sample_world giftprep giftprep-samples)
find_package(ZLIB REQUIRED)
giftprep_test(stages/replay_stage SOURCES stages/replay/replay_stage_test.cc DEPS giftprep_replay hdf5::hdf5 mujoco::mujoco ZLIB::ZLIB ${engine_test_deps})
add_dependencies(test_stages_replay_stage giftprep giftprep-samples)
# RoboCasa365's files: gzip, .npz (written here with zlib and minizip), mp4 decoded back.
find_package(PkgConfig REQUIRED)
pkg_check_modules(MINIZIP REQUIRED IMPORTED_TARGET minizip)
giftprep_test(stages/replay_robocasa_files SOURCES stages/replay/robocasa_files_test.cc
  DEPS giftprep_robocasa_files giftprep_video_reader giftprep_lerobot_export ZLIB::ZLIB
    PkgConfig::MINIZIP ${engine_test_deps})
giftprep_test(stages/replay_mujoco3 SOURCES stages/replay/mujoco3_test.cc DEPS giftprep_replay giftprep_render hdf5::hdf5 mujoco::mujoco ZLIB::ZLIB ${engine_test_deps})
add_dependencies(test_stages_replay_mujoco3 giftprep)

# Benchmarks (print figures; never run as tests).
add_executable(giftprep-replay-bench bench/replay_bench.cc)
target_compile_options(giftprep-replay-bench PRIVATE ${GIFTPREP_WARNINGS})
target_link_libraries(giftprep-replay-bench PRIVATE giftprep_replay giftprep_render mujoco::mujoco)
set_target_properties(giftprep-replay-bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
add_executable(giftprep-lerobot-export-bench bench/lerobot_export_bench.cc)
target_compile_options(giftprep-lerobot-export-bench PRIVATE ${GIFTPREP_WARNINGS})
target_link_libraries(giftprep-lerobot-export-bench PRIVATE giftprep_lerobot_export)
set_target_properties(giftprep-lerobot-export-bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
add_executable(giftprep-teacher-bench bench/teacher_bench.cc)
target_compile_options(giftprep-teacher-bench PRIVATE ${GIFTPREP_WARNINGS})
target_link_libraries(giftprep-teacher-bench PRIVATE giftprep_teacher_features)
set_target_properties(giftprep-teacher-bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})

giftprep_test(stages/goal_masks SOURCES stages/goal_masks/goal_masks_test.cc DEPS giftprep_goal_masks ${engine_test_deps})
add_dependencies(test_stages_goal_masks giftprep giftprep-samples)
giftprep_test(stages/affordance SOURCES stages/affordance/affordance_test.cc DEPS giftprep_affordance ${engine_test_deps})
giftprep_test(stages/affordance_annotate SOURCES stages/affordance/annotate_test.cc DEPS giftprep_affordance)
giftprep_test(stages/episode_doc SOURCES stages/episode/episode_doc_test.cc DEPS giftprep_episode)
add_dependencies(test_stages_affordance giftprep giftprep-samples)
giftprep_test(stages/teacher_resample SOURCES stages/teacher_features/resample_test.cc DEPS giftprep_teacher_features ${engine_test_deps})
giftprep_test(stages/teacher_features SOURCES stages/teacher_features/teacher_features_test.cc DEPS giftprep_teacher_features giftprep_cache ${engine_test_deps})
add_dependencies(test_stages_teacher_features giftprep giftprep-samples)
# Parquet through Arrow C++ (the LeRobot export's tables), read back with pyarrow.
giftprep_test(stages/lerobot_export_parquet SOURCES stages/lerobot_export/parquet_table_test.cc
  DEPS giftprep_lerobot_export ${engine_test_deps} nlohmann_json::nlohmann_json)
giftprep_test(stages/lerobot_export_dataset SOURCES stages/lerobot_export/lerobot_dataset_test.cc
  DEPS giftprep_lerobot_export ${engine_test_deps} nlohmann_json::nlohmann_json)
giftprep_test(stages/lerobot_export_workspace SOURCES stages/lerobot_export/workspace_export_test.cc
  DEPS giftprep_lerobot_export ${engine_test_deps} nlohmann_json::nlohmann_json)
add_dependencies(test_stages_lerobot_export_workspace giftprep giftprep-samples)
giftprep_test(stages/lerobot_export_stats SOURCES stages/lerobot_export/feature_stats_test.cc
  DEPS giftprep_lerobot_export ${engine_test_deps} nlohmann_json::nlohmann_json)
# The validation report: checks, integrity, drift, escaping; headless Chromium.
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
giftprep_test(stages/report SOURCES stages/report/report_test.cc DEPS giftprep_report giftprep_pipeline opencv_core opencv_imgcodecs ${engine_test_deps})
add_dependencies(test_stages_report giftprep giftprep-samples)
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
giftprep_test(stages/ingest SOURCES stages/ingest/ingest_test.cc DEPS giftprep_ingest giftprep_samples_rgbd opencv_core opencv_imgcodecs ${engine_test_deps})
add_dependencies(test_stages_ingest giftprep giftprep-samples)
giftprep_test(stages/ingest_frame_names SOURCES stages/ingest/frame_names_test.cc DEPS giftprep_ingest)
# The folder's files read one at a time, without the CLI or the sample world: masks, episode.json,
# camera.json and robot.jsonl straight through the ingest stage (inputs the fuzzers found).
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
giftprep_test(stages/ingest_inputs SOURCES stages/ingest/ingest_inputs_test.cc
  DEPS giftprep_ingest giftprep_test_support giftprep_pipeline opencv_core opencv_imgcodecs
    nlohmann_json::nlohmann_json)
# Every stage's options: parse, defaults, rules (pipeline/options.h field tables).
giftprep_test(stages/options
  SOURCES stages/affordance/affordance_options_test.cc stages/cache/cache_options_test.cc
    stages/goal_masks/goal_masks_options_test.cc stages/ingest/ingest_options_test.cc
    stages/object_poses/object_poses_options_test.cc stages/replay/replay_options_test.cc
    stages/report/report_options_test.cc stages/teacher_features/teacher_features_options_test.cc
  DEPS giftprep_affordance giftprep_cache giftprep_goal_masks giftprep_ingest giftprep_object_poses
    giftprep_replay giftprep_report giftprep_teacher_features ${engine_test_deps})
# The stages' documents (affordance.json, goal_masks.json, features.json, the cache file header).
giftprep_test(stages/artifact_docs
  SOURCES stages/affordance/affordance_doc_test.cc stages/goal_masks/goal_masks_doc_test.cc
    stages/teacher_features/features_doc_test.cc stages/cache/cache_file_test.cc
  DEPS giftprep_affordance giftprep_cache giftprep_goal_masks giftprep_teacher_features)
giftprep_test(stages/object_poses_stage SOURCES stages/object_poses/pose_stage_test.cc DEPS giftprep_samples_rgbd ${engine_test_deps})
add_dependencies(test_stages_object_poses_stage giftprep giftprep-samples)

# The Python side runs in the project environment (.venv: the pinned PyPI packages, Debian's numpy
# and torch). The cache reader (tools/python/giftprep_cache):
add_test(NAME python/cache_reader COMMAND ${GIFTPREP_PYTHON} -m unittest discover -s ${PROJECT_SOURCE_DIR}/tests/python -p "test_cache_reader.py" -v)
set_tests_properties(python/cache_reader PROPERTIES ENVIRONMENT "PYTHONPATH=${PROJECT_SOURCE_DIR}/tools/python;GIFTPREP_PYTHON=${GIFTPREP_PYTHON}")
# Hugging Face's safetensors library opens every file a sample-world build writes.
add_test(NAME python/safetensors_interop COMMAND ${GIFTPREP_PYTHON} -m unittest discover -s ${PROJECT_SOURCE_DIR}/tests/python -p "test_safetensors_interop.py" -v)
set_tests_properties(python/safetensors_interop PROPERTIES ENVIRONMENT
  "GIFTPREP_SOURCE_DIR=${PROJECT_SOURCE_DIR};GIFTPREP_BINARY_DIR=${PROJECT_BINARY_DIR};PYTHONPYCACHEPREFIX=${PROJECT_BINARY_DIR}/pycache")

# The real LeRobot (its own environment, .venv-lerobot: tools/requirements-lerobot.txt) loads the
# datasets `giftprep export lerobot` writes from a sample world.
set(GIFTPREP_LEROBOT_PYTHON ${PROJECT_SOURCE_DIR}/.venv-lerobot/bin/python)
add_test(NAME python/lerobot_export COMMAND ${GIFTPREP_LEROBOT_PYTHON} -m unittest discover -s ${PROJECT_SOURCE_DIR}/tests/python -p "test_lerobot_export.py" -v)
set_tests_properties(python/lerobot_export PROPERTIES ENVIRONMENT
  "GIFTPREP_SOURCE_DIR=${PROJECT_SOURCE_DIR};GIFTPREP_BINARY_DIR=${PROJECT_BINARY_DIR};PYTHONPYCACHEPREFIX=${PROJECT_BINARY_DIR}/pycache")

# Real LIBERO scenes: samples/libero/make_libero_demos.py builds them with LIBERO's own code
# (../shared/datasets/libero-src) in LIBERO's own environment (.venv-libero: robosuite 1.4,
# MuJoCo 2.3; tools/requirements-libero.txt) and writes LIBERO's released layout with LIBERO's
# scripts/create_dataset.py, plus robosuite's own segmentation as truth. The project then replays
# them through every stage (tests/python/test_libero_real.py, in the project environment).
set(GIFTPREP_LIBERO_DEMOS ${PROJECT_BINARY_DIR}/libero-demos)
add_test(NAME samples/libero_demos COMMAND ${PROJECT_SOURCE_DIR}/.venv-libero/bin/python
  ${PROJECT_SOURCE_DIR}/samples/libero/make_libero_demos.py
  --libero-src ${PROJECT_SOURCE_DIR}/../shared/datasets/libero-src --out ${GIFTPREP_LIBERO_DEMOS})
# COST: the fixture and its test run one after the other (about 5 + 3 minutes on one core), so
# ctest starts them first and fills the other core with the rest.
set_tests_properties(samples/libero_demos PROPERTIES FIXTURES_SETUP libero_demos TIMEOUT 900
  COST 10000 ENVIRONMENT "MUJOCO_GL=egl;PYTHONPYCACHEPREFIX=${PROJECT_BINARY_DIR}/pycache")
add_test(NAME python/libero_real COMMAND ${GIFTPREP_PYTHON} -m unittest discover -s ${PROJECT_SOURCE_DIR}/tests/python -p "test_libero_real.py" -v)
set_tests_properties(python/libero_real PROPERTIES FIXTURES_REQUIRED libero_demos TIMEOUT 900
  COST 9000
  ENVIRONMENT "GIFTPREP_SOURCE_DIR=${PROJECT_SOURCE_DIR};GIFTPREP_BINARY_DIR=${PROJECT_BINARY_DIR};GIFTPREP_LIBERO_DEMOS=${GIFTPREP_LIBERO_DEMOS};GIFTPREP_LIBERO_VENV=${PROJECT_SOURCE_DIR}/.venv-libero;PYTHONPYCACHEPREFIX=${PROJECT_BINARY_DIR}/pycache")
# RoboCasa's two layouts: samples/robocasa/make_robocasa_demos.py builds them with the real
# robosuite 1.5.2 (in the project environment; a Panda and a GR1 with Fourier hands on robosuite's
# own table and objects, named as RoboCasa names them) and writes each task as a RoboCasa v0.2
# HDF5 file and a RoboCasa365 LeRobot v2.1 folder; tests/python/test_robocasa.py replays both.
set(GIFTPREP_ROBOCASA_DEMOS ${PROJECT_BINARY_DIR}/robocasa-demos)
add_test(NAME samples/robocasa_demos COMMAND ${GIFTPREP_PYTHON}
  ${PROJECT_SOURCE_DIR}/samples/robocasa/make_robocasa_demos.py --out ${GIFTPREP_ROBOCASA_DEMOS})
# COST: like the LIBERO pair, started early (about 2 + 5 minutes on one core).
set_tests_properties(samples/robocasa_demos PROPERTIES FIXTURES_SETUP robocasa_demos TIMEOUT 900
  COST 8000 ENVIRONMENT "MUJOCO_GL=egl;PYTHONPYCACHEPREFIX=${PROJECT_BINARY_DIR}/pycache")
add_test(NAME python/robocasa COMMAND ${GIFTPREP_PYTHON} -m unittest discover -s ${PROJECT_SOURCE_DIR}/tests/python -p "test_robocasa.py" -v)
set_tests_properties(python/robocasa PROPERTIES FIXTURES_REQUIRED robocasa_demos TIMEOUT 1200
  COST 7000
  ENVIRONMENT "GIFTPREP_SOURCE_DIR=${PROJECT_SOURCE_DIR};GIFTPREP_BINARY_DIR=${PROJECT_BINARY_DIR};GIFTPREP_ROBOCASA_DEMOS=${GIFTPREP_ROBOCASA_DEMOS};PYTHONPYCACHEPREFIX=${PROJECT_BINARY_DIR}/pycache")

# The external teacher client against tools/teachers/numpy_teacher.py; the teachers compile.
giftprep_test(stages/teacher_external SOURCES stages/teacher_features/external_teacher_test.cc DEPS giftprep_teacher_features ${engine_test_deps})
add_test(NAME tools/teachers_compile COMMAND ${GIFTPREP_PYTHON} -m py_compile
  ${PROJECT_SOURCE_DIR}/tools/teachers/giftprep_teacher.py
  ${PROJECT_SOURCE_DIR}/tools/teachers/numpy_teacher.py
  ${PROJECT_SOURCE_DIR}/tools/teachers/vggt_teacher.py)
set_tests_properties(tools/teachers_compile PROPERTIES ENVIRONMENT "PYTHONPYCACHEPREFIX=${PROJECT_BINARY_DIR}/pycache")

# object_poses estimator: accuracy on the generated RGB-D samples, bad inputs; benchmark.
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
giftprep_library(giftprep_poses_test_support
  SOURCES stages/object_poses/sample_episode.cc
  PUBLIC_DEPS giftprep_object_poses_core
  PRIVATE_DEPS giftprep_samples_rgbd opencv_core opencv_imgcodecs nlohmann_json::nlohmann_json)
giftprep_test(stages/object_poses_estimator SOURCES stages/object_poses/estimator_test.cc
  DEPS giftprep_poses_test_support giftprep_object_poses_core ${engine_test_deps})
add_dependencies(test_stages_object_poses_estimator giftprep-samples)
if(GIFTPREP_BUILD_BENCHMARKS)
  add_executable(giftprep-poses-bench bench/poses_bench.cc)
  target_compile_options(giftprep-poses-bench PRIVATE ${GIFTPREP_WARNINGS})
  target_link_libraries(giftprep-poses-bench PRIVATE giftprep_poses_test_support
    giftprep_object_poses_core giftprep_test_support)
  set_target_properties(giftprep-poses-bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
endif()

# tools/slurm/: a real one-node Slurm cluster on this machine (slurm-wlm + munge from tools/bootstrap);
# the script stops its daemons itself before its own 420 s limit.
add_test(NAME tools/slurm_cluster COMMAND bash ${PROJECT_SOURCE_DIR}/tools/slurm/test_cluster.sh ${PROJECT_BINARY_DIR})
set_tests_properties(tools/slurm_cluster PROPERTIES TIMEOUT 600 RUN_SERIAL TRUE)

# The fuzz targets and the sanitized unit tests (GIFTPREP_FUZZ=ON, build-fuzz/).
if(GIFTPREP_FUZZ)
  add_subdirectory(fuzz)
  include(fuzz/sanitized_tests.cmake)
endif()
