terrafe_add_library(core
  SOURCES body_frame.cpp error.cpp file_io.cpp options.cpp progress.cpp se2.cpp thread_pool.cpp
  DEPS Eigen3::Eigen Threads::Threads)
