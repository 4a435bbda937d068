terrafe_add_test(test_experiments
  SOURCES collect_test.cpp datasets_test.cpp one_step_eval_test.cpp plotting_test.cpp reproduce_test.cpp cli_hardening_test.cpp kstep_eval_test.cpp timelapse_test.cpp oracle_rollout_test.cpp compare_test.cpp
  DEPS terrafe::experiments)
target_sources(test_experiments PRIVATE folder_lock_use_test.cpp navigation_options_test.cpp)
add_test(NAME cli.NavigateRangesExitTwoBeforeAnyOutput
         COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/cli_navigate_ranges_test.sh $<TARGET_FILE:terrafe>)
