# MuJoCo 3 from the project's Python environment.
#
# The official `mujoco` wheel (pinned in tools/requirements.txt, installed into .venv by
# tools/bootstrap) ships libmujoco.so.<version> and its C headers under
# site-packages/mujoco/{,include/}. This module turns them into the imported target
# mujoco::mujoco. The library is linked by its full path, so CMake writes its folder into the
# binaries' run path: they run without LD_LIBRARY_PATH.
#
# Inputs (cache variables):
#   GIFTPREP_VENV           the environment (default: <source>/.venv)
#   GIFTPREP_MUJOCO_MIN     the oldest accepted mjVERSION_HEADER (default 300, MuJoCo 3.0)
# Outputs: target mujoco::mujoco, GIFTPREP_MUJOCO_VERSION ("3.3.1"), GIFTPREP_PYTHON (the
# environment's interpreter, which tests and tools use).

set(GIFTPREP_VENV "${PROJECT_SOURCE_DIR}/.venv" CACHE PATH "Project Python environment")
set(GIFTPREP_MUJOCO_MIN 300 CACHE STRING "Oldest accepted MuJoCo (mjVERSION_HEADER)")
set(GIFTPREP_PYTHON "${GIFTPREP_VENV}/bin/python" CACHE FILEPATH "Project Python interpreter" FORCE)

if(NOT EXISTS "${GIFTPREP_PYTHON}")
  message(FATAL_ERROR "No Python environment at ${GIFTPREP_VENV} (GIFTPREP_VENV): run tools/bootstrap, "
                      "which creates it from tools/requirements.txt")
endif()

file(GLOB _gp_mujoco_libs "${GIFTPREP_VENV}/lib/python3*/site-packages/mujoco/libmujoco.so.*")
list(LENGTH _gp_mujoco_libs _gp_mujoco_count)
if(NOT _gp_mujoco_count EQUAL 1)
  message(FATAL_ERROR "Expected one libmujoco.so.* under ${GIFTPREP_VENV}/lib/python3*/site-packages/mujoco, "
                      "found ${_gp_mujoco_count} (${_gp_mujoco_libs}); run tools/bootstrap")
endif()
get_filename_component(_gp_mujoco_dir "${_gp_mujoco_libs}" DIRECTORY)
set(_gp_mujoco_include "${_gp_mujoco_dir}/include")
if(NOT EXISTS "${_gp_mujoco_include}/mujoco/mujoco.h")
  message(FATAL_ERROR "The mujoco wheel at ${_gp_mujoco_dir} has no include/mujoco/mujoco.h")
endif()

file(STRINGS "${_gp_mujoco_include}/mujoco/mujoco.h" _gp_mujoco_version_line
     REGEX "^#define mjVERSION_HEADER [0-9]+")
string(REGEX MATCH "[0-9]+$" _gp_mujoco_header "${_gp_mujoco_version_line}")
if(NOT _gp_mujoco_header OR _gp_mujoco_header LESS GIFTPREP_MUJOCO_MIN)
  message(FATAL_ERROR "MuJoCo at ${_gp_mujoco_dir} is version ${_gp_mujoco_header}; "
                      "at least ${GIFTPREP_MUJOCO_MIN} is required (GIFTPREP_MUJOCO_MIN)")
endif()
math(EXPR _gp_major "${_gp_mujoco_header} / 100")
math(EXPR _gp_minor "(${_gp_mujoco_header} / 10) % 10")
math(EXPR _gp_patch "${_gp_mujoco_header} % 10")
set(GIFTPREP_MUJOCO_VERSION "${_gp_major}.${_gp_minor}.${_gp_patch}")

if(NOT TARGET mujoco::mujoco)
  add_library(mujoco::mujoco SHARED IMPORTED GLOBAL)
  get_filename_component(_gp_mujoco_soname "${_gp_mujoco_libs}" NAME)
  set_target_properties(mujoco::mujoco PROPERTIES
    IMPORTED_LOCATION "${_gp_mujoco_libs}"
    IMPORTED_SONAME "${_gp_mujoco_soname}"
    INTERFACE_INCLUDE_DIRECTORIES "${_gp_mujoco_include}")
endif()
message(STATUS "MuJoCo ${GIFTPREP_MUJOCO_VERSION} from ${_gp_mujoco_dir}")
