if(TARGET mdreg_features3d)
  mdreg_add_test(features3d_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/features3d_test.cpp
    LIBS mdreg_measures mdreg_features3d mdreg_core ${PCL_LIBRARIES} TBB::tbb)
  target_include_directories(features3d_test SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
  target_compile_definitions(features3d_test PRIVATE ${PCL_DEFINITIONS})
endif()
# The 3dmatch protocol's ground-truth correspondences (eval/src/features3d/ground_truth.cpp).
if(TARGET mdreg_features3d)
  mdreg_add_test(ground_truth_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/ground_truth_test.cpp
    LIBS mdreg_features3d mdreg_metrics mdreg_core ${PCL_LIBRARIES})
  target_include_directories(ground_truth_test SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
  target_compile_definitions(ground_truth_test PRIVATE ${PCL_DEFINITIONS})
endif()
