cmake_minimum_required(VERSION 3.25)
# C is enabled as well as CXX because PCL's CMake config needs it.
project(giftprep VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
option(GIFTPREP_BUILD_TESTS "Build the tests" ON)
option(GIFTPREP_BUILD_BENCHMARKS "Build the benchmarks" ON)
# libFuzzer targets (tests/fuzz) and an ASan + UBSan build of the parsers' unit tests, in a build
# folder of their own (tools/fuzz makes build-fuzz/). Needs clang.
option(GIFTPREP_FUZZ "Build the fuzz targets and sanitize everything (clang only)" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  if(GIFTPREP_FUZZ)
    # Debug keeps assert() on; the sanitizer flags below set -O1.
    set(CMAKE_BUILD_TYPE Debug CACHE STRING "Build type" FORCE)
  else()
    set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
  endif()
endif()

if(GIFTPREP_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "GIFTPREP_FUZZ needs clang (libFuzzer): configure with CC=clang CXX=clang++")
  endif()
  if(NOT GIFTPREP_BUILD_TESTS)
    message(FATAL_ERROR "GIFTPREP_FUZZ needs GIFTPREP_BUILD_TESTS (the sanitized unit tests)")
  endif()
  # Every library gets coverage instrumentation for libFuzzer (fuzzer-no-link) and the sanitizers;
  # the fuzz targets add -fsanitize=fuzzer at link. UBSan findings abort, so libFuzzer sees them.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all
                      -fno-omit-frame-pointer -O1 -g)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(PkgConfig REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Threads REQUIRED)
find_package(simdjson REQUIRED)
pkg_check_modules(XXHASH REQUIRED IMPORTED_TARGET libxxhash)


set(GIFTPREP_WARNINGS -Wall -Wextra -Wpedantic -Wno-missing-field-initializers)

# giftprep_library(NAME SOURCES ... [PUBLIC_DEPS ...] [PRIVATE_DEPS ...])
# One library per module; heavy third-party headers go in PRIVATE_DEPS so they stay inside it.
function(giftprep_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
  add_library(${name} STATIC ${ARG_SOURCES})
  target_include_directories(${name} PUBLIC ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR}/generated)
  target_compile_options(${name} PRIVATE ${GIFTPREP_WARNINGS})
  target_link_libraries(${name} PUBLIC ${ARG_PUBLIC_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
  giftprep_use_pch(${name})
endfunction()

# giftprep_test(AREA/NAME SOURCES ... [DEPS ...] [ARGS ...])
# One GoogleTest executable per CTest test, named area/name so `ctest -R stages/replay` selects it.
function(giftprep_test test_name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS;ARGS" ${ARGN})
  string(REPLACE "/" "_" exe "test_${test_name}")
  add_executable(${exe} ${ARG_SOURCES})
  target_compile_options(${exe} PRIVATE ${GIFTPREP_WARNINGS})
  target_link_libraries(${exe} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gtest_main)
  giftprep_use_pch(${exe} TEST)
  add_test(NAME ${test_name} COMMAND ${exe} ${ARG_ARGS} WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(${test_name} PROPERTIES ENVIRONMENT
    "GIFTPREP_SOURCE_DIR=${PROJECT_SOURCE_DIR};GIFTPREP_BINARY_DIR=${PROJECT_BINARY_DIR};GIFTPREP_PYTHON=${GIFTPREP_PYTHON}")
endfunction()

# MuJoCo 3 comes from the project's Python environment (the official wheel); see the module.
include(tools/cmake/mujoco_from_venv.cmake)

# giftprep_embed(OUT_VAR SYMBOL FILE): generates a .cc defining
# `extern const char SYMBOL[]` with FILE's bytes, so schemas ship inside the binary.
function(giftprep_embed out_var symbol file)
  set(src ${PROJECT_SOURCE_DIR}/${file})
  set(gen ${PROJECT_BINARY_DIR}/generated/embed_${symbol}.cc)
  add_custom_command(OUTPUT ${gen}
    COMMAND ${CMAKE_COMMAND} -DSRC=${src} -DOUT=${gen} -DSYMBOL=${symbol}
            -P ${PROJECT_SOURCE_DIR}/tools/cmake/embed.cmake
    DEPENDS ${src} ${PROJECT_SOURCE_DIR}/tools/cmake/embed.cmake VERBATIM)
  set(${out_var} ${gen} PARENT_SCOPE)
endfunction()

if(GIFTPREP_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
endif()

# In the fuzz build, the heavy headers every translation unit includes (nlohmann/json above all)
# are compiled once into a precompiled header that each library, test and fuzz target reuses:
# sanitized and instrumented, they would otherwise dominate the build time CI pays.
if(GIFTPREP_FUZZ)
  set(giftprep_pch_headers <algorithm> <filesystem> <functional> <map> <memory> <optional> <set>
    <sstream> <string> <string_view> <vector> <nlohmann/json.hpp> <yaml-cpp/yaml.h>)
  add_library(giftprep_fuzz_pch STATIC tools/cmake/pch.cc)
  target_compile_options(giftprep_fuzz_pch PRIVATE ${GIFTPREP_WARNINGS})
  target_link_libraries(giftprep_fuzz_pch PRIVATE nlohmann_json::nlohmann_json yaml-cpp)
  target_precompile_headers(giftprep_fuzz_pch PRIVATE ${giftprep_pch_headers})
  add_library(giftprep_fuzz_test_pch STATIC tools/cmake/pch.cc)
  target_compile_options(giftprep_fuzz_test_pch PRIVATE ${GIFTPREP_WARNINGS})
  target_link_libraries(giftprep_fuzz_test_pch PRIVATE nlohmann_json::nlohmann_json yaml-cpp GTest::gtest)
  target_precompile_headers(giftprep_fuzz_test_pch PRIVATE ${giftprep_pch_headers} <gtest/gtest.h>)
endif()
# giftprep_use_pch(TARGET [TEST]): TARGET reuses the fuzz build's precompiled header (no-op in
# other builds).
function(giftprep_use_pch target)
  if(NOT GIFTPREP_FUZZ)
    return()
  endif()
  if(ARGN)
    target_precompile_headers(${target} REUSE_FROM giftprep_fuzz_test_pch)
  else()
    target_precompile_headers(${target} REUSE_FROM giftprep_fuzz_pch)
  endif()
endfunction()

add_subdirectory(pipeline)
add_subdirectory(stages)
add_subdirectory(samples)
add_subdirectory(tools)
if(GIFTPREP_BUILD_TESTS)
  add_subdirectory(tests)
endif()
