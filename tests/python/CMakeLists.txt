# Python tests: pytest files run by /usr/bin/python3 against build/python, one ctest entry
# per file. They need the tiny models of the python_models fixture (trained in seconds).
set(tiny_models_dir ${CMAKE_CURRENT_BINARY_DIR}/tiny_models)
add_test(NAME python.tiny_models
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/make_tiny_models.sh $<TARGET_FILE:terrafe> ${tiny_models_dir})
set_tests_properties(python.tiny_models PROPERTIES FIXTURES_SETUP terrafe_tiny_models TIMEOUT 300)
set(TERRAFE_TINY_MODELS_DIR ${tiny_models_dir} CACHE INTERNAL "models of the terrafe_tiny_models test fixture")

# The C++ side of the parity tests (test_parity.py): the same computations without the binding.
add_executable(python_reference reference_outputs.cpp)
target_link_libraries(python_reference PRIVATE terrafe::models terrafe::adapt terrafe::control terrafe::sim)
target_compile_options(python_reference PRIVATE -Wall -Wextra)
target_compile_definitions(python_reference PRIVATE
  $<$<BOOL:${TERRAFE_PYTHON_HAS_RUNTIME_MODEL}>:TERRAFE_PYTHON_HAS_RUNTIME_MODEL>
  $<$<BOOL:${TERRAFE_PYTHON_HAS_CONTROLLER}>:TERRAFE_PYTHON_HAS_CONTROLLER>)

execute_process(COMMAND ${Python_EXECUTABLE} -c "import numpy, pytest" RESULT_VARIABLE python_test_deps_missing
  OUTPUT_QUIET ERROR_QUIET)
if(python_test_deps_missing)
  message(WARNING "Python tests skipped: ${Python_EXECUTABLE} lacks numpy or pytest (scripts/install-deps)")
  return()
endif()

file(GLOB python_test_files CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.py)
foreach(test_file ${python_test_files})
  get_filename_component(test_name ${test_file} NAME_WE)
  add_test(NAME python.${test_name}
    COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider ${test_file})
  set_tests_properties(python.${test_name} PROPERTIES
    FIXTURES_REQUIRED terrafe_tiny_models
    TIMEOUT 300
    ENVIRONMENT "PYTHONPATH=${TERRAFE_PYTHON_MODULE_DIR};TERRAFE_TINY_MODELS=${tiny_models_dir};TERRAFE_PY_REFERENCE=$<TARGET_FILE:python_reference>;TERRAFE_SOURCE_DIR=${PROJECT_SOURCE_DIR};OMP_NUM_THREADS=1")
endforeach()
