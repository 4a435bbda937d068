terrafe_add_library(sim
  SOURCES friction.cpp terrain.cpp vehicle.cpp world.cpp simulator.cpp odometry.cpp collect.cpp
  DEPS terrafe::core
  PRIVATE_DEPS nlohmann_json::nlohmann_json fmt::fmt)
