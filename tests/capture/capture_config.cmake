# mdreg-capture --dump-config / --config: round trip, command line wins, strict keys and values.
if(TARGET mdreg-capture)
  add_test(NAME mdreg_capture_config COMMAND bash ${CMAKE_CURRENT_LIST_DIR}/capture_config_test.sh)
  set_tests_properties(mdreg_capture_config PROPERTIES
    ENVIRONMENT "MDREG_BIN=${CMAKE_BINARY_DIR}/bin;MDREG_SOURCE_DIR=${CMAKE_SOURCE_DIR}" TIMEOUT 120)
endif()
