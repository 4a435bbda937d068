find_package(Torch REQUIRED)
# torch-free sources (exported models, unicycle, manifest) and the single LibTorch TU.
terrafe_add_library(models
  SOURCES basis_set.cpp checkpoint.cpp dynamics_model.cpp function_encoder.cpp model_config.cpp
          torch_networks.cpp transition_batch.cpp
  DEPS terrafe::core Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE_DEPS torch)
# torch_networks.h is internal: train/ and the model tests reach it through this path.
set(TERRAFE_MODELS_INTERNAL_DIR ${CMAKE_CURRENT_SOURCE_DIR} CACHE INTERNAL "")
