add_executable(terrafe main.cpp)
target_link_libraries(terrafe PRIVATE terrafe::core CLI11::CLI11)
install(TARGETS terrafe RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
