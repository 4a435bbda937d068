terrafe_add_test(test_experiments
  SOURCES collect_test.cpp datasets_test.cpp one_step_eval_test.cpp plotting_test.cpp reproduce_test.cpp cli_hardening_test.cpp kstep_eval_test.cpp rollout_diagnosis_test.cpp timelapse_test.cpp oracle_rollout_test.cpp compare_test.cpp
  DEPS terrafe::experiments)
target_sources(test_experiments PRIVATE folder_lock_use_test.cpp navigation_options_test.cpp)
add_test(NAME cli.NavigateRangesExitTwoBeforeAnyOutput
         COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/cli_navigate_ranges_test.sh $<TARGET_FILE:terrafe>)
target_sources(test_experiments PRIVATE job_graph_test.cpp sweep_test.cpp)
# The Slurm executor on a real single-node Slurm (scripts/slurm-local); skipped (77) only where
# Slurm cannot start (not root, packages missing). One instance at a time within a ctest run.
add_test(NAME experiments.SlurmExecutorMatchesLocalAndSurvivesADriverKill
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/slurm_integration_test.sh $<TARGET_FILE:terrafe> ${PROJECT_SOURCE_DIR})
set_tests_properties(experiments.SlurmExecutorMatchesLocalAndSurvivesADriverKill
                     PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 900 RESOURCE_LOCK slurm_local)
