add_executable(terrafe main.cpp cmd_collect.cpp cmd_data.cpp cmd_eval.cpp cmd_train.cpp)
target_link_libraries(terrafe PRIVATE terrafe::experiments CLI11::CLI11)
target_compile_options(terrafe PRIVATE -Wall -Wextra)
install(TARGETS terrafe RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
