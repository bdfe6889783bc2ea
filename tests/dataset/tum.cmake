# import-tum: the library on a TUM-format sequence built from the shared Kinect frames, and the
# command line through rotate, verify and mdreg-eval.
if(TARGET mdreg_tum)
  mdreg_add_test(tum_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/tum_test.cpp
    LIBS mdreg_tum opencv_core opencv_imgcodecs)
  target_include_directories(tum_test SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_include_directories(tum_test PRIVATE ${CMAKE_SOURCE_DIR}/dataset/src)  # png.hpp
  add_dependencies(tum_test mdreg-dataset)  # TumCli runs the tools
  if(TARGET mdreg-eval)
    add_dependencies(tum_test mdreg-eval)
    target_compile_definitions(tum_test PRIVATE MDREG_TEST_HAVE_EVAL=1)
  endif()
endif()
