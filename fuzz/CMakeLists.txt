# libFuzzer harnesses (issue 12, E.25), built with clang in a build of their own:
#   cmake -S . -B build-fuzz -G Ninja -DCMAKE_CXX_COMPILER=clang++ -DTERRAFE_FUZZ=ON \
#         -DBUILD_TESTING=OFF -DBUILD_BENCHMARKS=OFF && cmake --build build-fuzz --target fuzzers
# (`make fuzz FUZZ_SECONDS=N` does this and runs each harness for N seconds; `make test`
# runs each for a few seconds from its seed corpus through the ctest entries below).
# The terrafe libraries a harness links get libFuzzer's coverage instrumentation plus
# AddressSanitizer and UndefinedBehaviorSanitizer; the harnesses link libFuzzer's main.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "TERRAFE_FUZZ needs clang and libFuzzer: configure with -DCMAKE_CXX_COMPILER=clang++ "
                      "(Debian: clang libclang-rt-14-dev, see scripts/install-deps)")
endif()

# Checks of issue-12 fixes that live on other branches (row invariant of item 18, only
# terrafe errors for bad MPPI JSON, unbounded K, T, iterations and grids of items 16-17):
# turn on once those are merged.
option(TERRAFE_FUZZ_PENDING_CHECKS "Fuzz harnesses also assert the fixes not merged yet" OFF)

set(TERRAFE_FUZZ_SANITIZERS -fsanitize=address,undefined -fno-sanitize-recover=undefined)
foreach(library terrafe_core terrafe_data terrafe_sim terrafe_models terrafe_control)
  if(TARGET ${library})
    target_compile_options(${library} PRIVATE -fsanitize=fuzzer-no-link ${TERRAFE_FUZZ_SANITIZERS}
                           -fno-omit-frame-pointer -g)
    # Whatever links an instrumented library gets the sanitizer runtimes with it.
    target_link_options(${library} INTERFACE ${TERRAFE_FUZZ_SANITIZERS})
  endif()
endforeach()

# The libraries train (LibTorch) and experiments (which links train) are configured but
# not built by this build: the harnesses that read through their code compile the one
# source they need themselves (below), instrumented like the harness.

# Seconds and runs per harness in the ctest entries (CI: a fresh 2-core machine).
set(TERRAFE_FUZZ_TEST_SECONDS 5 CACHE STRING "Seconds each fuzz harness runs under ctest")
set(TERRAFE_FUZZ_TEST_RUNS 20000 CACHE STRING "Most executions of each fuzz harness under ctest")

enable_testing()
add_custom_target(fuzzers)
# terrafe_add_fuzzer(<name> DEPS ... [MAX_LEN n]): fuzz_<name> from fuzz_<name>.cpp, its seeds in
# corpus/<name>/, a ctest entry fuzz.<name>.
function(terrafe_add_fuzzer name)
  cmake_parse_arguments(ARG "" "MAX_LEN" "DEPS" ${ARGN})
  set(target fuzz_${name})
  add_executable(${target} ${target}.cpp)
  target_link_libraries(${target} PRIVATE ${ARG_DEPS})
  target_compile_options(${target} PRIVATE -fsanitize=fuzzer ${TERRAFE_FUZZ_SANITIZERS} -fno-omit-frame-pointer -g
                         -Wall -Wextra)
  target_link_options(${target} PRIVATE -fsanitize=fuzzer ${TERRAFE_FUZZ_SANITIZERS})
  # The row invariant (issue 12 item 18) is fixed: always checked.
  target_compile_definitions(${target} PRIVATE TERRAFE_FUZZ_ROW_INVARIANT)
  if(TERRAFE_FUZZ_PENDING_CHECKS)
    target_compile_definitions(${target} PRIVATE TERRAFE_FUZZ_PENDING_CHECKS)
  endif()
  add_dependencies(fuzzers ${target})
  if(NOT ARG_MAX_LEN)
    set(ARG_MAX_LEN 4096)
  endif()
  # A fixed seed and a bounded number of runs: the same executions on every machine
  # that is fast enough; new inputs go to a scratch folder, never into the source tree.
  add_test(NAME fuzz.${name}
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run-fuzzer --fresh $<TARGET_FILE:${target}> ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name}
                   ${CMAKE_CURRENT_BINARY_DIR}/work/${name} -seed=1 -runs=${TERRAFE_FUZZ_TEST_RUNS}
                   -max_total_time=${TERRAFE_FUZZ_TEST_SECONDS} -max_len=${ARG_MAX_LEN} -timeout=10
                   -rss_limit_mb=2048)
  set_tests_properties(fuzz.${name} PROPERTIES TIMEOUT 120 LABELS fuzz)
endfunction()

terrafe_add_fuzzer(log_preprocess DEPS terrafe::data MAX_LEN 16384)
terrafe_add_fuzzer(manifest DEPS terrafe::models nlohmann_json::nlohmann_json)
terrafe_add_fuzzer(terrain DEPS terrafe::sim nlohmann_json::nlohmann_json)
terrafe_add_fuzzer(mppi_config DEPS terrafe::control nlohmann_json::nlohmann_json)
terrafe_add_fuzzer(controller_yaml DEPS terrafe::control)
terrafe_add_fuzzer(terrain_name DEPS terrafe::sim terrafe::core nlohmann_json::nlohmann_json MAX_LEN 256)

# The Slurm configuration and the sbatch script it goes into (experiments/job_graph.cpp).
find_package(yaml-cpp REQUIRED)
terrafe_add_fuzzer(slurm_config DEPS terrafe::core yaml-cpp fmt::fmt nlohmann_json::nlohmann_json)
target_sources(fuzz_slurm_config PRIVATE ${PROJECT_SOURCE_DIR}/src/experiments/job_graph.cpp
                                         ${PROJECT_SOURCE_DIR}/src/experiments/subprocess.cpp)

# The LibTorch weights (.pt) of a checkpoint (train/torch_networks.cpp, LoadNetwork);
# LibTorch itself is not instrumented. Its seeds: make_checkpoint_pt_seeds (not built by
# `fuzzers`), see seeds/make_checkpoint_pt_seeds.cpp.
find_package(Torch REQUIRED)
terrafe_add_fuzzer(checkpoint_pt DEPS terrafe::models torch MAX_LEN 32768)
target_sources(fuzz_checkpoint_pt PRIVATE ${PROJECT_SOURCE_DIR}/src/train/torch_networks.cpp)
target_include_directories(fuzz_checkpoint_pt PRIVATE ${PROJECT_SOURCE_DIR}/src/train)
add_executable(make_checkpoint_pt_seeds EXCLUDE_FROM_ALL seeds/make_checkpoint_pt_seeds.cpp
                                        ${PROJECT_SOURCE_DIR}/src/train/torch_networks.cpp)
target_link_libraries(make_checkpoint_pt_seeds PRIVATE terrafe::models torch)
target_include_directories(make_checkpoint_pt_seeds PRIVATE ${PROJECT_SOURCE_DIR}/src/train)
# clang 14 with libstdc++ 12 cannot compile LibTorch 1.13's headers as C++20 (a
# std::vector of the incomplete c10::IValue in ATen/core/List.h): these two are C++17,
# the standard LibTorch is built with.
set_target_properties(fuzz_checkpoint_pt make_checkpoint_pt_seeds PROPERTIES CXX_STANDARD 17)
# LibTorch 1.13's PyTorchStreamReader leaks its zip reader (about 1 kB, miniz's state) when
# its constructor rejects a file (fuzz/findings/README.md): not a leak of terrafe's, and
# one that would stop every run, so leaks are not reported for this harness.
set_tests_properties(fuzz.checkpoint_pt PROPERTIES ENVIRONMENT "ASAN_OPTIONS=detect_leaks=0")
