# Online coefficient estimation (no LibTorch: only the exported, torch-free model API).
terrafe_add_library(adapt
  SOURCES least_squares.cpp change_detector.cpp coefficient_estimator.cpp estimators.cpp calibration.cpp rollout_fit.cpp
          meta_estimators.cpp
          prior_shrinkage.cpp
  DEPS terrafe::models terrafe::data terrafe::core Eigen3::Eigen)
