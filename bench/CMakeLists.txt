# One benchmark program per module (bench_<module>.cpp).
foreach(module sim data models train)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/bench_${module}.cpp)
    terrafe_add_benchmark(bench_${module} SOURCES bench_${module}.cpp DEPS terrafe::${module})
  endif()
endforeach()
