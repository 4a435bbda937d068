# The runtime: exported models, unicycle, manifests and the runtime model file. No
# LibTorch here (tests/models/link_interface_test.cmake checks it); the LibTorch side
# of the models (torch_networks, .pt checkpoints) lives in train/.
terrafe_add_library(models
  SOURCES basis_set.cpp checkpoint.cpp dynamics_model.cpp function_encoder.cpp model_config.cpp prior.cpp
          rollout.cpp runtime_model.cpp transition_batch.cpp
          alpaca_model.cpp
          node_gradient.cpp
          maml_model.cpp
  DEPS terrafe::core Eigen3::Eigen nlohmann_json::nlohmann_json)
