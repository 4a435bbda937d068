find_package(Torch REQUIRED)
terrafe_add_library(train
  SOURCES evaluate.cpp metrics_csv.cpp trainer.cpp
  DEPS terrafe::models terrafe::data nlohmann_json::nlohmann_json
  PRIVATE_DEPS torch)
target_include_directories(terrafe_train PRIVATE ${TERRAFE_MODELS_INTERNAL_DIR})
