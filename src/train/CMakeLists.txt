find_package(Torch REQUIRED)
find_package(TerrafeDnnl REQUIRED)
terrafe_add_library(train
  SOURCES evaluate.cpp metrics_csv.cpp multistep_loss.cpp runtime_export.cpp torch_networks.cpp trainer.cpp
    native/bf16_gemm.cpp
    native/native_engine.cpp
    native/torch_bridge.cpp
    step_timing.cpp
          alpaca_trainer.cpp
          maml_trainer.cpp
          meta_options.cpp
  DEPS terrafe::models terrafe::data terrafe::adapt nlohmann_json::nlohmann_json
  PRIVATE_DEPS torch DNNL::dnnl Threads::Threads)
# torch_networks.h is internal: train/ and the LibTorch parity tests reach it through this path.
set(TERRAFE_TRAIN_INTERNAL_DIR ${CMAKE_CURRENT_SOURCE_DIR} CACHE INTERNAL "")
