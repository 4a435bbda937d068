add_executable(terrafe main.cpp cmd_adapt.cpp cmd_bench.cpp
                       cmd_bench_train.cpp
                       cmd_collect.cpp cmd_data.cpp cmd_eval.cpp cmd_kstep.cpp cmd_compare.cpp cmd_navigate.cpp
                       cmd_plot.cpp cmd_reproduce.cpp cmd_train.cpp cmd_export.cpp cmd_sweep.cpp)
target_link_libraries(terrafe PRIVATE terrafe::experiments terrafe::bench_support CLI11::CLI11)
foreach(module adapt control)
  if(TARGET terrafe::${module})
    target_link_libraries(terrafe PRIVATE terrafe::${module})
  endif()
endforeach()
target_compile_options(terrafe PRIVATE -Wall -Wextra)
install(TARGETS terrafe RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
