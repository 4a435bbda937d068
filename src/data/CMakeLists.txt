terrafe_add_library(data
  SOURCES dataset.cpp log_io.cpp preprocess.cpp sample_times.cpp split.cpp stats.cpp twist_pose.cpp
  DEPS terrafe::core
  PRIVATE_DEPS fmt::fmt)
