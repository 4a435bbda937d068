terrafe_add_library(experiments
  SOURCES datasets.cpp one_step_eval.cpp
  DEPS terrafe::train terrafe::data terrafe::models fmt::fmt)
