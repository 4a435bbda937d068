# Every *_test.cpp here goes into test_control. LibTorch is linked for the parity tests
# against the training-side model (src/train/torch_networks.h).
find_package(Torch REQUIRED)
file(GLOB control_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
if(control_tests AND TARGET terrafe::control)
  terrafe_add_test(test_control SOURCES ${control_tests} DEPS terrafe::control terrafe::experiments torch)
  target_include_directories(test_control PRIVATE ${TERRAFE_TRAIN_INTERNAL_DIR})
endif()
