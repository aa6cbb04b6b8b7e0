# Apache Arrow and Parquet (C++) from the project's Python environment.
#
# Debian bookworm packages no Arrow. The `pyarrow` wheel (pinned in tools/requirements.txt,
# installed into .venv by tools/bootstrap) ships libarrow.so.<abi> and libparquet.so.<abi> with
# their C++ headers under site-packages/pyarrow/{,include/}, for building extensions against it.
# They are built with the C++11 string ABI (std::__cxx11), the default of Debian's GCC, by a
# newer GCC whose extra runtime is linked in statically (the manylinux way): they need nothing
# newer than glibc 2.28 and GLIBCXX 3.4.22, both older than bookworm's. This module turns
# them into the imported targets Arrow::arrow and Arrow::parquet, linked by full path so that
# the binaries' run path finds them without LD_LIBRARY_PATH (the wheel has no unversioned
# library names; pyarrow.create_library_symlinks() would write them into site-packages).
#
# Inputs: GIFTPREP_VENV (set by mujoco_from_venv.cmake).
# Outputs: targets Arrow::arrow, Arrow::parquet; GIFTPREP_ARROW_VERSION ("25.0.1").

if(NOT GIFTPREP_VENV)
  message(FATAL_ERROR "arrow_from_venv.cmake needs GIFTPREP_VENV (set by mujoco_from_venv.cmake)")
endif()
set(_gp_site_glob "${GIFTPREP_VENV}/lib/python3*/site-packages/pyarrow")

function(_gp_arrow_library out name)
  file(GLOB _libs "${_gp_site_glob}/lib${name}.so.[0-9]*")
  list(LENGTH _libs _count)
  if(NOT _count EQUAL 1)
    message(FATAL_ERROR "Expected one lib${name}.so.<abi> under ${_gp_site_glob}, found ${_count} "
                        "(${_libs}); run tools/bootstrap, which installs pyarrow from tools/requirements.txt")
  endif()
  set(${out} "${_libs}" PARENT_SCOPE)
endfunction()

_gp_arrow_library(_gp_libarrow arrow)
_gp_arrow_library(_gp_libparquet parquet)
get_filename_component(_gp_arrow_dir "${_gp_libarrow}" DIRECTORY)
set(_gp_arrow_include "${_gp_arrow_dir}/include")
foreach(_header arrow/api.h parquet/arrow/writer.h arrow/util/config.h)
  if(NOT EXISTS "${_gp_arrow_include}/${_header}")
    message(FATAL_ERROR "The pyarrow wheel at ${_gp_arrow_dir} has no include/${_header}")
  endif()
endforeach()
file(STRINGS "${_gp_arrow_include}/arrow/util/config.h" _gp_arrow_version_line
     REGEX "^#define ARROW_VERSION_STRING ")
string(REGEX MATCH "[0-9]+\\.[0-9]+\\.[0-9]+" GIFTPREP_ARROW_VERSION "${_gp_arrow_version_line}")
# A reinstalled wheel (another version, other library names) reconfigures the build.
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${_gp_arrow_include}/arrow/util/config.h")

foreach(_name arrow parquet)
  if(NOT TARGET Arrow::${_name})
    add_library(Arrow::${_name} SHARED IMPORTED GLOBAL)
    get_filename_component(_soname "${_gp_lib${_name}}" NAME)
    set_target_properties(Arrow::${_name} PROPERTIES
      IMPORTED_LOCATION "${_gp_lib${_name}}"
      IMPORTED_SONAME "${_soname}"
      INTERFACE_INCLUDE_DIRECTORIES "${_gp_arrow_include}")
  endif()
endforeach()
set_property(TARGET Arrow::parquet PROPERTY INTERFACE_LINK_LIBRARIES Arrow::arrow)
message(STATUS "Arrow ${GIFTPREP_ARROW_VERSION} (Parquet) from ${_gp_arrow_dir}")
