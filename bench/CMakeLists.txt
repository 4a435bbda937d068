# Every bench_<name>.cpp becomes a Google Benchmark program linked to all of terrafe.
file(GLOB bench_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
foreach(source ${bench_sources})
  get_filename_component(name ${source} NAME_WE)
  set(deps terrafe::experiments terrafe::bench_support)
  foreach(module adapt control)
    if(TARGET terrafe::${module})
      list(APPEND deps terrafe::${module})
    endif()
  endforeach()
  terrafe_add_benchmark(${name} SOURCES ${source} DEPS ${deps})
  target_compile_definitions(${name} PRIVATE TERRAFE_SHARED_DATA_DIR="${PROJECT_SOURCE_DIR}/../shared/data")
endforeach()

# The rollout-engine benchmark compares against a LibTorch-eager rollout of the same model.
if(TARGET bench_rollout_engine)
  find_package(Torch REQUIRED)
  target_link_libraries(bench_rollout_engine PRIVATE torch)
  target_include_directories(bench_rollout_engine PRIVATE ${TERRAFE_TRAIN_INTERNAL_DIR})
endif()

# The training engine's GEMM microbenchmark: oneDNN's primitives against the hand kernels
# (src/train/native/bf16_gemm.h, internal to train/).
if(TARGET bench_train_gemm)
  find_package(TerrafeDnnl REQUIRED)
  target_link_libraries(bench_train_gemm PRIVATE DNNL::dnnl)
  target_include_directories(bench_train_gemm PRIVATE ${TERRAFE_TRAIN_INTERNAL_DIR})
endif()
