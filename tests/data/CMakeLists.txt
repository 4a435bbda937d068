terrafe_add_test(test_data
  SOURCES log_io_test.cpp preprocess_test.cpp real_logs_test.cpp split_test.cpp dataset_test.cpp bursty_log_test.cpp twist_pose_test.cpp
    read_file_test.cpp preprocess_invariant_test.cpp
  DEPS terrafe::data)

# A bursty copy of a run folder, for trying the loader by hand (not a test).
add_executable(make_bursty_log make_bursty_log.cpp)
target_link_libraries(make_bursty_log PRIVATE terrafe::data)
target_include_directories(make_bursty_log PRIVATE ${PROJECT_SOURCE_DIR}/tests)
