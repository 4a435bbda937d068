# One library per module; dependencies point one way (see DESIGN.md).
foreach(module core sim data models train adapt control experiments)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
