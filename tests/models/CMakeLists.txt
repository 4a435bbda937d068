find_package(Torch REQUIRED)
terrafe_add_test(test_models
  SOURCES rk4_test.cpp function_encoder_test.cpp unicycle_test.cpp torch_models_test.cpp
  DEPS terrafe::models torch)
target_include_directories(test_models PRIVATE ${TERRAFE_MODELS_INTERNAL_DIR})
