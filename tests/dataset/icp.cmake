if(TARGET mdreg_core)
  mdreg_add_test(icp_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/icp_test.cpp LIBS mdreg_core)
endif()
