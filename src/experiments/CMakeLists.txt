terrafe_add_library(experiments
  SOURCES collect.cpp datasets.cpp one_step_eval.cpp
  DEPS terrafe::train terrafe::data terrafe::models terrafe::sim fmt::fmt)
