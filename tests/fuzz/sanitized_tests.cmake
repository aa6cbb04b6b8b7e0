# Included by tests/CMakeLists.txt in a GIFTPREP_FUZZ build: the unit tests of the parsers of
# outside data, built with ASan + UBSan like everything there, get the label "sanitized".
# Left out: the MuJoCo rendering / replay tests and the end-to-end CLI tests (too slow sanitized,
# and they need the whole project built), and the tests of the pipeline's own records and of the
# stages' documents, whose libraries (and the build time CI pays for them) the fuzz targets do not
# need. `giftprep_fuzz` builds exactly what tools/test runs here.
set(giftprep_sanitized_tests
  pipeline/hash pipeline/yaml_schema pipeline/options pipeline/tensor_file pipeline/isolation
  stages/replay_bddl stages/replay_hdf5_source stages/ingest_frame_names stages/ingest_inputs
  stages/teacher_resample stages/teacher_external)
add_custom_target(giftprep_fuzz)
add_dependencies(giftprep_fuzz giftprep_fuzz_targets)
foreach(t ${giftprep_sanitized_tests})
  string(REPLACE "/" "_" exe "test_${t}")
  add_dependencies(giftprep_fuzz ${exe})
  set_property(TEST ${t} APPEND PROPERTY LABELS sanitized)
  set_property(TEST ${t} APPEND PROPERTY ENVIRONMENT
    "ASAN_OPTIONS=halt_on_error=1:detect_leaks=1:abort_on_error=1"
    "UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1"
    "LSAN_OPTIONS=suppressions=${PROJECT_SOURCE_DIR}/tests/fuzz/lsan.supp:print_suppressions=0")
endforeach()
