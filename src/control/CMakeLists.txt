# Shared by the rollout engine and MPPI: every .cpp here is part of terrafe::control.
find_package(TerrafeDnnl REQUIRED)
find_package(yaml-cpp REQUIRED)
file(GLOB control_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
if(control_sources)
  terrafe_add_library(control
    SOURCES ${control_sources}
    DEPS terrafe::models terrafe::adapt Eigen3::Eigen Threads::Threads
    PRIVATE_DEPS DNNL::dnnl yaml-cpp fmt::fmt)
endif()
