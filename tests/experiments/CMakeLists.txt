terrafe_add_test(test_experiments
  SOURCES collect_test.cpp datasets_test.cpp one_step_eval_test.cpp plotting_test.cpp reproduce_test.cpp cli_hardening_test.cpp kstep_eval_test.cpp timelapse_test.cpp
  DEPS terrafe::experiments)
