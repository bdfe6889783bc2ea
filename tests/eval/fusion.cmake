# MDv and MDv+ (eval/src/fusion).
if(TARGET mdreg_fusion)
  mdreg_add_test(fusion_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/fusion_test.cpp LIBS mdreg_fusion)
endif()
# MDv and MDv+ on SE(3) (view samples).
if(TARGET mdreg_fusion)
  mdreg_add_test(fusion6d_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/fusion6d_test.cpp LIBS mdreg_fusion mdreg_metrics)
endif()
