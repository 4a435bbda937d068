terrafe_add_test(test_core
  SOURCES body_frame_test.cpp se2_test.cpp options_test.cpp file_io_test.cpp rng_test.cpp thread_pool_test.cpp
  DEPS terrafe::core)
target_sources(test_core PRIVATE folder_lock_test.cpp memory_test.cpp progress_test.cpp statistics_test.cpp
                                 yaml_test.cpp)
find_package(yaml-cpp REQUIRED)
target_link_libraries(test_core PRIVATE yaml-cpp)
