# MDv and MDv+ (eval/src/fusion).
if(TARGET mdreg_fusion)
  mdreg_add_test(fusion_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/fusion_test.cpp LIBS mdreg_fusion)
endif()
