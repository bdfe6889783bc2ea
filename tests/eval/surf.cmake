if(TARGET mdreg_surf)
  mdreg_add_test(surf_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/surf_test.cpp
    LIBS mdreg_surf mdreg_core opencv_imgproc opencv_features2d opencv_calib3d)
endif()
