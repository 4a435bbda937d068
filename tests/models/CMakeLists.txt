# The runtime's tests link no LibTorch (the LibTorch side is tested in tests/train).
terrafe_add_test(test_models
  SOURCES rk4_test.cpp function_encoder_test.cpp unicycle_test.cpp runtime_model_test.cpp
          fe_res_test.cpp rollout_test.cpp
  DEPS terrafe::models)

# The runtime/training split as the build sees it: the link closure of the runtime
# libraries (INTERFACE_LINK_LIBRARIES, private deps of static libraries included as
# $<LINK_ONLY:...>) must not reach LibTorch, and a binary linking only terrafe::control
# must not load it.
function(terrafe_link_closure target out_var)
  set(seen "")
  set(queue ${target})
  while(queue)
    list(POP_FRONT queue item)
    string(REGEX REPLACE "^\\$<LINK_ONLY:(.*)>$" "\\1" item "${item}")
    if(item STREQUAL "" OR item IN_LIST seen)
      continue()
    endif()
    list(APPEND seen ${item})
    if(TARGET ${item})
      get_target_property(aliased ${item} ALIASED_TARGET)
      if(aliased)
        list(APPEND queue ${aliased})
        continue()
      endif()
      foreach(property LINK_LIBRARIES INTERFACE_LINK_LIBRARIES)
        get_target_property(libs ${item} ${property})
        if(libs)
          list(APPEND queue ${libs})
        endif()
      endforeach()
    endif()
  endwhile()
  set(${out_var} "${seen}" PARENT_SCOPE)
endfunction()

foreach(runtime models control)
  if(TARGET terrafe::${runtime})
    terrafe_link_closure(terrafe::${runtime} closure)
    string(REPLACE ";" "|" closure "${closure}")
    add_test(NAME ${runtime}_link_interface_has_no_torch
             COMMAND ${CMAKE_COMMAND} -DTARGET=terrafe::${runtime} "-DCLOSURE=${closure}"
                     -P ${CMAKE_CURRENT_SOURCE_DIR}/check_no_torch.cmake)
  endif()
endforeach()

# Layering (DESIGN.md): the runtime does not depend on the simulator or the experiments.
foreach(runtime models adapt control)
  if(TARGET terrafe::${runtime})
    terrafe_link_closure(terrafe::${runtime} closure)
    string(REPLACE ";" "|" closure "${closure}")
    add_test(NAME ${runtime}_link_interface_has_no_sim
             COMMAND ${CMAKE_COMMAND} -DTARGET=terrafe::${runtime} "-DCLOSURE=${closure}"
                     "-DFORBIDDEN=terrafe::sim|terrafe::experiments|terrafe::train|sim|experiments|train"
                     -P ${CMAKE_CURRENT_SOURCE_DIR}/check_no_torch.cmake)
  endif()
endforeach()

if(TARGET terrafe::control)
  add_executable(runtime_link_probe runtime_link_probe.cpp)
  target_link_libraries(runtime_link_probe PRIVATE terrafe::control)
  add_test(NAME runtime_binary_has_no_libtorch
           COMMAND ${CMAKE_COMMAND} -DBINARY=$<TARGET_FILE:runtime_link_probe>
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/check_no_torch.cmake)
endif()
