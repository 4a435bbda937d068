# oneDNN without its CMake config: Debian's dnnl-config.cmake requires OpenCL
# development files (its GPU runtime), which the CPU rollout engine does not use.
# Defines the imported target DNNL::dnnl.
find_path(DNNL_INCLUDE_DIR oneapi/dnnl/dnnl.hpp)
find_library(DNNL_LIBRARY NAMES dnnl)
include(FindPackageHandleStandardArgs)
find_package_handle_standard_args(TerrafeDnnl REQUIRED_VARS DNNL_LIBRARY DNNL_INCLUDE_DIR)
if(TerrafeDnnl_FOUND AND NOT TARGET DNNL::dnnl)
  add_library(DNNL::dnnl UNKNOWN IMPORTED)
  set_target_properties(DNNL::dnnl PROPERTIES
    IMPORTED_LOCATION "${DNNL_LIBRARY}"
    INTERFACE_INCLUDE_DIRECTORIES "${DNNL_INCLUDE_DIR}")
endif()
