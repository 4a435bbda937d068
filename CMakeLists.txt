cmake_minimum_required(VERSION 3.22)
project(terrafe VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(BUILD_TESTING "Build the GoogleTest suite" ON)
option(BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)
option(TERRAFE_BUILD_PYTHON "Build the Python module (python/, pybind11) and its tests" ON)
option(TERRAFE_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(TERRAFE_FUZZ "Build the libFuzzer harnesses in fuzz/ (needs clang; see fuzz/CMakeLists.txt)" OFF)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
endif()

if(TERRAFE_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(TerrafeHelpers)
include(GNUInstallDirs)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(fmt REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Threads REQUIRED)

add_subdirectory(src)
add_subdirectory(bench/support)
add_subdirectory(apps/terrafe)
if(TERRAFE_FUZZ)
  add_subdirectory(fuzz)
endif()

if(BUILD_TESTING)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  add_subdirectory(tests)
endif()

if(BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()

if(TERRAFE_BUILD_PYTHON)
  add_subdirectory(python)
endif()
# Whether a runtime library (what a robot links) still links LibTorch: then the installed
# package must find Torch for everyone; otherwise only for find_package(terrafe COMPONENTS train).
set(TERRAFE_RUNTIME_LINKS_TORCH OFF)
foreach(runtime_target terrafe_core terrafe_sim terrafe_data terrafe_models terrafe_adapt terrafe_control)
  if(TARGET ${runtime_target})
    get_target_property(runtime_links ${runtime_target} LINK_LIBRARIES)
    if("torch" IN_LIST runtime_links)
      set(TERRAFE_RUNTIME_LINKS_TORCH ON)
    endif()
  endif()
endforeach()
if(BUILD_TESTING)
  add_subdirectory(examples)
endif()

# Installation: `find_package(terrafe)` from another project.
include(CMakePackageConfigHelpers)
install(DIRECTORY include/terrafe DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(EXPORT terrafeTargets NAMESPACE terrafe:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/terrafe)
configure_package_config_file(cmake/terrafeConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/terrafeConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/terrafe)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/terrafeConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/terrafeConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/terrafeConfigVersion.cmake
  cmake/FindTerrafeDnnl.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/terrafe)
