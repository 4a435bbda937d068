terrafe_add_test(test_adapt
  SOURCES least_squares_test.cpp estimator_test.cpp online_estimators_test.cpp rollout_fit_test.cpp
          meta_estimators_test.cpp
          prior_shrinkage_test.cpp
  DEPS terrafe::adapt)
