cmake_minimum_required(VERSION 3.25)
# C is enabled as well as CXX because PCL's CMake config needs it.
project(giftprep VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(GIFTPREP_BUILD_TESTS "Build the tests" ON)
option(GIFTPREP_BUILD_BENCHMARKS "Build the benchmarks" ON)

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
endfunction()

# giftprep_test(AREA/NAME SOURCES ... [DEPS ...] [ARGS ...])
# One GoogleTest executable per CTest test, named area/name so `ctest -R stages/replay` selects it.
function(giftprep_test test_name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS;ARGS" ${ARGN})
  string(REPLACE "/" "_" exe "test_${test_name}")
  add_executable(${exe} ${ARG_SOURCES})
  target_compile_options(${exe} PRIVATE ${GIFTPREP_WARNINGS})
  target_link_libraries(${exe} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gtest_main)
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

add_subdirectory(pipeline)
add_subdirectory(stages)
add_subdirectory(samples)
add_subdirectory(tools)
if(GIFTPREP_BUILD_TESTS)
  add_subdirectory(tests)
endif()
