# Benchmark harnesses shared by `terrafe bench` and the bench/ programs: not part of the
# installed libraries (DESIGN.md: benchmarks and their harnesses live in bench/).
add_library(terrafe_bench_support STATIC
  controller_benchmark.cpp mppi_benchmark.cpp rollout_engine_benchmark.cpp
  train_benchmark.cpp
  precision_accuracy.cpp)
add_library(terrafe::bench_support ALIAS terrafe_bench_support)
target_include_directories(terrafe_bench_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(terrafe_bench_support PUBLIC terrafe::control terrafe::train)
target_compile_options(terrafe_bench_support PRIVATE -Wall -Wextra -Wpedantic)
