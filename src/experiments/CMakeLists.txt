find_package(yaml-cpp REQUIRED)
terrafe_add_library(experiments
  SOURCES collect.cpp datasets.cpp job_graph.cpp sweep.cpp one_step_eval.cpp plotting.cpp subprocess.cpp adapt_curve.cpp adapt_switch.cpp navigation.cpp oracle_rollout.cpp training.cpp reproduce.cpp kstep_eval.cpp timelapse.cpp compare.cpp rollout_diagnosis.cpp
          meta_training.cpp
  DEPS terrafe::adapt terrafe::control terrafe::train terrafe::data terrafe::models terrafe::sim fmt::fmt
  PRIVATE_DEPS yaml-cpp)
