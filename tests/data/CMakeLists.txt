terrafe_add_test(test_data
  SOURCES log_io_test.cpp preprocess_test.cpp real_logs_test.cpp split_test.cpp dataset_test.cpp
  DEPS terrafe::data)
