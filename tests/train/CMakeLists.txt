find_package(Torch REQUIRED)
terrafe_add_test(test_train
  SOURCES trainer_test.cpp torch_models_test.cpp multistep_test.cpp
          meta_trainer_test.cpp
  DEPS terrafe::train torch)
# torch_models_test reaches the internal LibTorch model (src/train/torch_networks.h).
target_include_directories(test_train PRIVATE ${TERRAFE_TRAIN_INTERNAL_DIR})
