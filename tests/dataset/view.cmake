# View samples (mdreg-dataset view): rendering, ground truth, noise, catalogue schema 2.
if(TARGET mdreg_core)
  mdreg_add_test(view_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/view_test.cpp
                 LIBS mdreg_core ${HDF5_CXX_LIBRARIES} ${HDF5_LIBRARIES})
  target_include_directories(view_test SYSTEM PRIVATE ${HDF5_INCLUDE_DIRS})
endif()
# View as a library function: the command line's samples, progress, stopping, bad arguments.
if(TARGET mdreg_core)
  mdreg_add_test(view_command_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/view_command_test.cpp LIBS mdreg_core)
  add_dependencies(view_command_test mdreg-dataset)  # compared with the command line
endif()
