if(TARGET mdreg_eval)
  mdreg_add_test(mdreg_eval_driver_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/driver_test.cpp
    ${CMAKE_CURRENT_LIST_DIR}/median_vote.cpp LIBS mdreg_eval)
  add_test(NAME mdreg_eval_cli COMMAND bash ${CMAKE_CURRENT_LIST_DIR}/eval_cli_test.sh)
  add_test(NAME mdreg_eval_quiet COMMAND bash ${CMAKE_CURRENT_LIST_DIR}/eval_quiet_test.sh)
  set_tests_properties(mdreg_eval_quiet PROPERTIES
    ENVIRONMENT "MDREG_BIN=${CMAKE_BINARY_DIR}/bin;MDREG_SOURCE_DIR=${CMAKE_SOURCE_DIR};MDREG_PYTHON=${Python_EXECUTABLE}"
    TIMEOUT 600)
  set_tests_properties(mdreg_eval_cli PROPERTIES
    ENVIRONMENT "MDREG_BIN=${CMAKE_BINARY_DIR}/bin;MDREG_SOURCE_DIR=${CMAKE_SOURCE_DIR}" TIMEOUT 600)
endif()
