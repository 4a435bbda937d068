# The `terrafe` Python module (pybind11) over the runtime libraries; lands in
# build/python/terrafe.cpython-*.so. Built for Debian's /usr/bin/python3, the interpreter
# that sees python3-numpy (the `python3` first on PATH may be a different one).
if(TERRAFE_SANITIZE)
  # An ASan-instrumented module cannot be imported by an uninstrumented interpreter.
  message(STATUS "terrafe Python module skipped in the sanitizer build")
  return()
endif()
if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python interpreter the module is built for")
endif()
find_package(Python 3.9 COMPONENTS Interpreter Development.Module)
set(PYBIND11_FINDPYTHON ON)
find_package(pybind11 2.6 CONFIG)
if(NOT Python_FOUND OR NOT pybind11_FOUND)
  message(WARNING "terrafe Python module skipped: needs pybind11-dev and python3-dev (scripts/install-deps)")
  return()
endif()

set(python_sources src/module.cpp src/models.cpp src/adapt.cpp src/control.cpp src/sim.cpp src/data.cpp)
set(python_deps terrafe::models terrafe::adapt terrafe::control terrafe::sim terrafe::data terrafe::core)
# The adaptive controller binding joins once control::AdaptiveController exists.
set(TERRAFE_PYTHON_HAS_CONTROLLER OFF)
if(EXISTS ${PROJECT_SOURCE_DIR}/include/terrafe/control/adaptive_controller.h)
  set(TERRAFE_PYTHON_HAS_CONTROLLER ON)
  list(APPEND python_sources src/controller.cpp)
endif()

# NO_EXTRAS: no LTO (a serial link of the static libraries on 2 cores) and no stripping.
# The runtime model loader (models::LoadModel) replaces the checkpoint loader once it exists.
set(TERRAFE_PYTHON_HAS_RUNTIME_MODEL OFF)
if(EXISTS ${PROJECT_SOURCE_DIR}/src/models/runtime_model.cpp)
  set(TERRAFE_PYTHON_HAS_RUNTIME_MODEL ON)
endif()

pybind11_add_module(terrafe_python NO_EXTRAS ${python_sources})
set_target_properties(terrafe_python PROPERTIES OUTPUT_NAME terrafe LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(terrafe_python PRIVATE ${python_deps} nlohmann_json::nlohmann_json)
target_compile_options(terrafe_python PRIVATE -Wall -Wextra)
target_compile_definitions(terrafe_python PRIVATE TERRAFE_VERSION="${PROJECT_VERSION}"
  $<$<BOOL:${TERRAFE_PYTHON_HAS_CONTROLLER}>:TERRAFE_PYTHON_HAS_CONTROLLER>
  $<$<BOOL:${TERRAFE_PYTHON_HAS_RUNTIME_MODEL}>:TERRAFE_PYTHON_HAS_RUNTIME_MODEL>)
set(TERRAFE_PYTHON_MODULE_DIR ${CMAKE_CURRENT_BINARY_DIR} CACHE INTERNAL "folder holding the terrafe Python module")
set(TERRAFE_PYTHON_HAS_CONTROLLER ${TERRAFE_PYTHON_HAS_CONTROLLER} CACHE INTERNAL "")

if(BUILD_TESTING)
  add_subdirectory(${PROJECT_SOURCE_DIR}/tests/python ${CMAKE_BINARY_DIR}/tests/python)
endif()
