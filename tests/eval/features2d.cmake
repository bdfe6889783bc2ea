if(TARGET mdreg_features2d)
  mdreg_add_test(features2d_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/features2d_test.cpp
    LIBS mdreg_measures mdreg_features2d mdreg_core opencv_imgproc)
endif()
# 6-DoF poses from 2D matches (PnP and rigid) on a real frame under a known view motion.
if(TARGET mdreg_features2d)
  mdreg_add_test(pose2d_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/pose2d_test.cpp LIBS mdreg_features2d mdreg_metrics mdreg_core)
endif()
