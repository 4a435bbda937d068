# Fault injection (issue 12, E.26): the CLI killed with SIGKILL mid-run must resume to
# byte-identical results. Runs the real `terrafe` binary, so it depends on it. Each test runs
# the CLI ~20 times (a reference, then rounds of killed and resumed runs): on 2 loaded cores the
# reproduce test took > 300 s, hence the longer timeout (it asserts no time).
terrafe_add_test(test_fault_injection
  SOURCES fault_injection_test.cpp
  DEPS terrafe::core nlohmann_json::nlohmann_json
  TIMEOUT 900)
target_compile_definitions(test_fault_injection PRIVATE TERRAFE_CLI="$<TARGET_FILE:terrafe>")
add_dependencies(test_fault_injection terrafe)
