find_package(Torch REQUIRED)
terrafe_add_test(test_train
  SOURCES trainer_test.cpp torch_models_test.cpp multistep_test.cpp
          meta_trainer_test.cpp
  DEPS terrafe::train torch)
# torch_models_test reaches the internal LibTorch model (src/train/torch_networks.h).
target_include_directories(test_train PRIVATE ${TERRAFE_TRAIN_INTERNAL_DIR})
# The native training engine against LibTorch autograd and the LibTorch trainer.
terrafe_add_test(test_native_engine
  SOURCES native_engine_test.cpp
  DEPS terrafe::train torch)
target_include_directories(test_native_engine PRIVATE ${TERRAFE_TRAIN_INTERNAL_DIR})
# The hand AVX-512 bf16 GEMM of the native engine against a double-precision reference.
terrafe_add_test(test_bf16_gemm
  SOURCES bf16_gemm_test.cpp
  DEPS terrafe::train)
target_include_directories(test_bf16_gemm PRIVATE ${TERRAFE_TRAIN_INTERNAL_DIR})
