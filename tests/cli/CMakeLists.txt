# Runs the terrafe binary itself: exit statuses, option checks before any output, -q.
terrafe_add_test(test_cli SOURCES
  cli_test.cpp
  precision_cli_test.cpp
  DEPS terrafe::experiments)
target_compile_definitions(test_cli PRIVATE TERRAFE_CLI_PATH="$<TARGET_FILE:terrafe>")
add_dependencies(test_cli terrafe)
