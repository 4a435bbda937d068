terrafe_add_test(test_sim
  SOURCES friction_test.cpp terrain_test.cpp physics_test.cpp world_test.cpp simulator_test.cpp collect_test.cpp
  DEPS terrafe::sim)
