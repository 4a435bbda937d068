# The examples run as a user would run them (ctest entries, no in-tree targets):
#   examples.cpp     installs terrafe into a temporary prefix, builds examples/cpp against
#                    it with find_package(terrafe) and drives 30 s on ice;
#   examples.python  examples/python/drive_on_ice.py on build/python (plots the path);
#   examples.python_quickstart  examples/python/quickstart.py, the README's listing.
# They drive the tiny model of the terrafe_tiny_models fixture (tests/python) and need the
# adaptive controller; the C++ one also needs the runtime model loader (models::LoadModel).
if(NOT EXISTS ${PROJECT_SOURCE_DIR}/include/terrafe/control/adaptive_controller.h OR NOT TERRAFE_TINY_MODELS_DIR)
  message(STATUS "examples tests skipped: no adaptive controller or no tiny-model fixture")
  return()
endif()

if(EXISTS ${PROJECT_SOURCE_DIR}/src/models/runtime_model.cpp)
  add_test(NAME examples.cpp
    COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_cpp_example.sh ${CMAKE_BINARY_DIR} ${PROJECT_SOURCE_DIR}
            ${TERRAFE_TINY_MODELS_DIR}/fe ${CMAKE_CURRENT_BINARY_DIR}/cpp ${TERRAFE_RUNTIME_LINKS_TORCH})
  set_tests_properties(examples.cpp PROPERTIES FIXTURES_REQUIRED terrafe_tiny_models TIMEOUT 900)
else()
  message(STATUS "examples.cpp skipped: no runtime model loader (src/models/runtime_model.cpp) yet")
endif()

if(TARGET terrafe_python)
  add_test(NAME examples.python
    COMMAND ${Python_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/python/drive_on_ice.py ${TERRAFE_TINY_MODELS_DIR}/fe
            --seconds 30 --plot ${CMAKE_CURRENT_BINARY_DIR}/drive_on_ice.png)
  set_tests_properties(examples.python PROPERTIES FIXTURES_REQUIRED terrafe_tiny_models TIMEOUT 600
    ENVIRONMENT "PYTHONPATH=${TERRAFE_PYTHON_MODULE_DIR};OMP_NUM_THREADS=1")
  add_test(NAME examples.python_quickstart
    COMMAND ${Python_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/python/quickstart.py ${TERRAFE_TINY_MODELS_DIR}/fe
            ${TERRAFE_TINY_MODELS_DIR}/logs/scene1)
  set_tests_properties(examples.python_quickstart PROPERTIES FIXTURES_REQUIRED terrafe_tiny_models TIMEOUT 600
    ENVIRONMENT "PYTHONPATH=${TERRAFE_PYTHON_MODULE_DIR};OMP_NUM_THREADS=1")
endif()
