# An application using an installed terrafe: cmake -S . -B build -DCMAKE_PREFIX_PATH=<prefix>
cmake_minimum_required(VERSION 3.22)
project(terrafe_drive_on_ice LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(terrafe 0.1 REQUIRED)
add_executable(drive_on_ice drive_on_ice.cpp)
target_link_libraries(drive_on_ice PRIVATE terrafe::control terrafe::sim)
